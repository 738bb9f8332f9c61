//! Every example's result is pinned: `rockstudy run examples/<name>.json` must print the
//! same bytes as when its digest was recorded. A refactor keeps them; a deliberate change
//! of the physics or the output re-records them with `ROCKSTUDY_BLESS=1 cargo test --release
//! --test examples` and says why in its commit. On a mismatch the new output is written to
//! `target/examples-actual/<name>.json` for diffing against the recorded commit's output.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn digest_path(name: &str) -> PathBuf {
    root()
        .join("tests/data/examples")
        .join(format!("{name}.sha256"))
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn check(name: &str) {
    let spec = root().join("examples").join(format!("{name}.json"));
    let out = Command::new(env!("CARGO_BIN_EXE_rockstudy"))
        .arg("run")
        .arg(&spec)
        .output()
        .expect("rockstudy runs");
    assert!(
        out.status.success(),
        "{name}: exit {:?}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    round_trips(name, &spec, &out.stdout);
    let digest = hex(&Sha256::digest(&out.stdout));
    let path = digest_path(name);
    if std::env::var_os("ROCKSTUDY_BLESS").is_some() {
        std::fs::create_dir_all(path.parent().expect("digest dir")).expect("digest dir");
        std::fs::write(&path, format!("{digest}\n")).expect("digest written");
        return;
    }
    let recorded = std::fs::read_to_string(&path)
        .unwrap_or_else(|_| panic!("{name}: no recorded digest {}", path.display()));
    if recorded.trim() != digest {
        let dir = root().join("target/examples-actual");
        let _ = std::fs::create_dir_all(&dir);
        let actual = dir.join(format!("{name}.json"));
        let _ = std::fs::write(&actual, &out.stdout);
        panic!(
            "{name}: result changed (sha256 {digest}, recorded {}); new output in {}",
            recorded.trim(),
            actual.display()
        );
    }
}

/// The example's result decodes into its kind's typed output, and encoding that again
/// gives the same JSON text (members in the same order, every number the same) as the
/// result without what the run adds (`kind`, `inputs`, `warnings`): nothing a plot or a
/// CSV table reads is lost or changed by decoding.
fn round_trips(name: &str, spec: &Path, stdout: &[u8]) {
    let text = std::fs::read_to_string(spec).expect("example spec");
    let spec = rockstudy::StudySpec::from_json_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
    let result: serde_json::Value =
        serde_json::from_slice(stdout).unwrap_or_else(|e| panic!("{name}: result JSON: {e}"));
    let again = spec
        .reencode(&result)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let mut bare = result;
    if let Some(obj) = bare.as_object_mut() {
        for k in ["kind", "inputs", "warnings"] {
            obj.shift_remove(k);
        }
    }
    let (want, got) = (bare.to_string(), again.to_string());
    if want != got {
        let at = want
            .bytes()
            .zip(got.bytes())
            .position(|(a, b)| a != b)
            .unwrap_or(want.len().min(got.len()));
        let from = at.saturating_sub(80);
        panic!(
            "{name}: the decoded result re-encodes differently at byte {at}:\n  result: …{}\n  again:  …{}",
            String::from_utf8_lossy(&want.as_bytes()[from..(at + 80).min(want.len())]),
            String::from_utf8_lossy(&got.as_bytes()[from..(at + 80).min(got.len())])
        );
    }
}

macro_rules! examples {
    ($($test:ident => $name:literal),* $(,)?) => {
        const NAMES: &[&str] = &[$($name),*];
        $(
            #[test]
            fn $test() {
                check($name);
            }
        )*
    };
}

examples! {
    fig_4_10_mcm_transient_sweep => "fig-4.10-mcm-transient-sweep",
    fig_5_11_scm_steady_state_sweep => "fig-5.11-scm-steady-state-sweep",
    fig_6_2_6_8_sensitivity => "fig-6.2-6.8-sensitivity",
    fig_7_3_stochastic_17mph => "fig-7.3-stochastic-17mph",
    fig_9_x_stochastic_rms_vs_speed => "fig-9.x-stochastic-rms-vs-speed",
    monte_carlo_17mph => "monte-carlo-17mph",
    morris_screening => "morris-screening",
    periodic_response_scm => "periodic-response-scm",
    fleet_wedge_wear => "fleet-wedge-wear",
    fleet_rare_event => "fleet-rare-event",
    sobol_morris_check => "sobol-morris-check",
    optimize_fleet_exceedance => "optimize-fleet-exceedance",
    sec_8_3_stochastic_minimax => "sec-8.3-stochastic-minimax",
    simulate_mcm_15mph => "simulate-mcm-15mph",
    simulate_scm_15mph => "simulate-scm-15mph",
    table_6_1_group1_ps => "table-6.1-group1-ps",
    table_6_1_group2_rc => "table-6.1-group2-rc",
    table_6_1_group3_nm_multistart => "table-6.1-group3-nm-multistart",
}

#[test]
fn every_example_file_is_pinned() {
    let mut files: Vec<String> = std::fs::read_dir(Path::new(&root()).join("examples"))
        .expect("examples/")
        .filter_map(|e| {
            let p = e.ok()?.path();
            let stem = p.file_stem()?.to_string_lossy().into_owned();
            (p.extension()? == "json").then_some(stem)
        })
        .collect();
    files.sort();
    let mut names: Vec<String> = NAMES.iter().map(|s| s.to_string()).collect();
    names.sort();
    assert_eq!(
        files, names,
        "add the new example to tests/examples.rs and bless it"
    );
}
