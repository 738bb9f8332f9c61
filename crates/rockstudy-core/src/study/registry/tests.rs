use super::*;
use crate::spec::ModelKind;

#[test]
fn every_error_of_a_spec_is_reported_at_once_type_errors_included() {
    // Issue 16 bug 6: a value of the wrong type used to hide every other error.
    let e = StudySpec::from_json_str(
        r#"{"kind":"sweep","vehicle":{"m_c":-1,"k":"x","mass":3},"speeds_mph":{"from":20,"to":5,"step":1}}"#,
    )
    .unwrap_err();
    let fields: Vec<&str> = e.fields().iter().map(|f| f.field.as_str()).collect();
    for want in ["vehicle.k", "vehicle.mass", "vehicle.m_c", "speeds_mph.to"] {
        assert!(fields.contains(&want), "{want} missing from {fields:?}");
    }
    assert!(matches!(e, SpecError::Malformed(_)), "{e:?}");
    // The defaulted `k` is not also reported as out of range.
    assert_eq!(
        fields.iter().filter(|f| **f == "vehicle.k").count(),
        1,
        "{fields:?}"
    );
}

#[test]
fn a_wrongly_typed_required_field_is_reported_once() {
    let e = StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":"fast","duration_s":-1}"#)
        .unwrap_err();
    let fields: Vec<&str> = e.fields().iter().map(|f| f.field.as_str()).collect();
    assert_eq!(fields, ["speed_mph"], "{e}");
}

#[test]
fn kinds_are_the_registered_ones_in_order() {
    assert_eq!(
        KINDS,
        [
            "simulate",
            "sweep",
            "sensitivity",
            "optimize",
            "stochastic",
            "stochastic_optimize",
            "monte_carlo",
            "periodic_response",
            "fleet",
            "sobol"
        ]
    );
}

#[test]
fn a_minimal_simulate_spec_parses_with_defaults() {
    let s = StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":15}"#).unwrap();
    match s.into_inner() {
        StudySpec::Simulate(s) => {
            assert_eq!(s.model, ModelKind::Mcm);
            assert_eq!(s.duration_s, 15.0);
            assert_eq!(s.vehicle, VehicleParams::default());
        }
        _ => panic!(),
    }
}

#[test]
fn a_negative_mass_names_the_field() {
    let e = StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":15,"vehicle":{"m_c":-5}}"#)
        .unwrap_err();
    assert_eq!(e.fields()[0].field, "vehicle.m_c");
}

#[test]
fn an_unknown_nested_field_names_its_path() {
    let e = StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":15,"vehicle":{"mass":5}}"#)
        .unwrap_err();
    assert_eq!(e.fields()[0].field, "vehicle.mass", "{e}");
}

#[test]
fn a_wrong_type_names_the_field() {
    let e = StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":"fast"}"#).unwrap_err();
    assert_eq!(e.fields()[0].field, "speed_mph", "{e}");
}

#[test]
fn an_unknown_kind_is_rejected_listing_the_kinds() {
    let e = StudySpec::from_json_str(r#"{"kind":"teleport"}"#).unwrap_err();
    assert_eq!(e.fields()[0].field, "kind");
    assert!(e.fields()[0].message.contains("simulate"), "{e}");
}

fn vehicle_of(s: &StudySpec) -> VehicleParams {
    s.vehicle().clone()
}

#[test]
fn each_kind_starts_from_its_preset_and_vehicle_fields_override_it() {
    let viii = VehicleParams::appendix_viii();
    for (spec, want) in [
        (
            r#"{"kind":"simulate","speed_mph":15}"#,
            VehicleParams::default(),
        ),
        (r#"{"kind":"sweep"}"#, VehicleParams::default()),
        (r#"{"kind":"stochastic","speed_mph":17}"#, viii.clone()),
        (r#"{"kind":"stochastic_optimize"}"#, viii.clone()),
        (r#"{"kind":"monte_carlo"}"#, viii.clone()),
        (
            r#"{"kind":"simulate","speed_mph":15,"vehicle_preset":"appendix_viii"}"#,
            viii.clone(),
        ),
        (
            r#"{"kind":"stochastic","speed_mph":17,"vehicle_preset":"appendix_iv"}"#,
            VehicleParams::default(),
        ),
        (
            r#"{"kind":"monte_carlo","vehicle_preset":"appendix_viii","vehicle":{"c_c":0,"f_c":0}}"#,
            VehicleParams {
                c_c: 0.0,
                f_c: 0.0,
                ..viii.clone()
            },
        ),
    ] {
        let s = StudySpec::from_json_str(spec).unwrap_or_else(|e| panic!("{spec}: {e}"));
        assert_eq!(vehicle_of(&s), want, "{spec}");
    }
}

#[test]
fn the_parsed_spec_reproduces_itself_whatever_the_default_preset() {
    // The parsed spec holds the merged vehicle in full, so its serialization parses
    // back to the same spec under either default.
    let s = StudySpec::from_json_str(
        r#"{"kind":"stochastic","speed_mph":17,"vehicle_preset":"appendix_iv","vehicle":{"k":30000}}"#,
    )
    .unwrap();
    let again = StudySpec::from_value(serde_json::to_value(&s).unwrap()).unwrap();
    assert_eq!(s, again);
}

#[test]
fn an_unknown_or_mistyped_preset_names_the_field() {
    for spec in [
        r#"{"kind":"stochastic","speed_mph":17,"vehicle_preset":"appendix_ix"}"#,
        r#"{"kind":"simulate","speed_mph":15,"vehicle_preset":4}"#,
    ] {
        let e = StudySpec::from_json_str(spec).unwrap_err();
        assert_eq!(e.fields()[0].field, "vehicle_preset", "{e}");
        assert!(e.fields()[0].message.contains("appendix_viii"), "{e}");
    }
    // A preset does not hide an unknown vehicle field.
    let e = StudySpec::from_json_str(
        r#"{"kind":"stochastic","speed_mph":17,"vehicle_preset":"appendix_viii","vehicle":{"mass":1}}"#,
    )
    .unwrap_err();
    assert_eq!(e.fields()[0].field, "vehicle.mass", "{e}");
}

#[test]
fn trailing_garbage_is_rejected() {
    assert!(StudySpec::from_json_str(r#"{"kind":"simulate","speed_mph":15} x"#).is_err());
}

#[test]
fn the_spec_schema_is_one_schema_per_kind_each_requiring_its_kind_tag() {
    let mut g = schemars::SchemaGenerator::default();
    let root = g.subschema_for::<StudySpec>();
    // Asked twice, the kinds' schemas are tagged once.
    let _ = g.subschema_for::<StudySpec>();
    let defs = g.take_definitions(false);
    assert!(root.get("$ref").is_some(), "{root:?}");
    let spec = &defs["StudySpec"];
    let mapping = spec["discriminator"]["mapping"].as_object().unwrap();
    let kinds: Vec<&str> = mapping.keys().map(String::as_str).collect();
    assert_eq!(kinds, KINDS);
    assert_eq!(spec["oneOf"].as_array().unwrap().len(), KINDS.len());
    for (kind, r) in mapping {
        let name = r.as_str().unwrap().rsplit('/').next().unwrap();
        let def = &defs[name];
        assert_eq!(def["properties"]["kind"]["const"], *kind, "{name}");
        assert!(def["properties"]["vehicle_preset"].is_object(), "{name}");
        let required: Vec<&str> = def["required"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_str)
            .collect();
        assert_eq!(
            required.iter().filter(|r| **r == "kind").count(),
            1,
            "{name}: {required:?}"
        );
    }
    let outputs = output_schemas(&mut g);
    assert_eq!(
        outputs.iter().map(|(k, _)| *k).collect::<Vec<_>>(),
        KINDS.to_vec()
    );
}
