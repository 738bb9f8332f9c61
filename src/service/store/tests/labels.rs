//! Issue 16 on both backends: labels stored and filtered, ids found by prefix.

use super::*;
use crate::service::meta::StudyMeta;

pub(super) async fn labels_filter_and_ids_are_found_by_prefix(backend: Backend) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        let labelled = |name: &str, tags: &[&str]| NewStudy {
            meta: StudyMeta {
                name: Some(name.into()),
                tags: tags.iter().map(|t| t.to_string()).collect(),
                notes: Some("n".into()),
            },
            ..new(None)
        };
        let Inserted::Created(a) = s
            .insert(labelled("Baseline Car", &["review", "a_b"]), 10)
            .await
            .unwrap()
        else {
            panic!()
        };
        let Inserted::Created(b) = s
            .insert(labelled("Candidate 100%", &["review"]), 10)
            .await
            .unwrap()
        else {
            panic!()
        };
        s.insert(new(None), 10).await.unwrap();
        let ids = |f: ListFilter| async move {
            s.list(&ListFilter { limit: 10, ..f })
                .await
                .unwrap()
                .into_iter()
                .map(|r| r.id)
                .collect::<Vec<_>>()
        };
        let by_name = |n: &str| ListFilter {
            name: Some(n.into()),
            ..Default::default()
        };
        let by_tag = |t: &str| ListFilter {
            tag: Some(t.into()),
            ..Default::default()
        };
        assert_eq!(
            ids(by_name("baseline")).await,
            vec![a.id.clone()],
            "any case"
        );
        assert_eq!(ids(by_name("100%")).await, vec![b.id.clone()]);
        assert!(ids(by_name("%")).await.len() == 1, "% is literal");
        assert_eq!(
            ids(by_tag("review")).await,
            vec![b.id.clone(), a.id.clone()]
        );
        assert_eq!(ids(by_tag("a_b")).await, vec![a.id.clone()]);
        assert!(ids(by_tag("a")).await.is_empty(), "a tag matches whole");
        assert!(ids(by_tag("axb")).await.is_empty(), "_ is literal");
        let got = s.get(&a.id).await.unwrap().unwrap().meta();
        assert_eq!(got.name.as_deref(), Some("Baseline Car"));
        assert_eq!(got.tags, vec!["review", "a_b"]);
        let changed = s
            .set_meta(&a.id, &StudyMeta::default())
            .await
            .unwrap()
            .unwrap();
        assert_eq!(changed.meta(), StudyMeta::default());
        assert!(s
            .set_meta("nope", &StudyMeta::default())
            .await
            .unwrap()
            .is_none());

        // Prefixes: rewrite two ids to share their first 8 characters.
        for (row, new) in [
            (&a, "abcdef01-1111-4000-8000-000000000000"),
            (&b, "abcdef01-2222-4000-8000-000000000000"),
        ] {
            writer!(s, |db| sqlx::query(
                "UPDATE studies SET id = $1 WHERE id = $2"
            )
            .bind(new)
            .bind(&row.id)
            .execute(db)
            .await
            .unwrap()
            .rows_affected());
        }
        assert_eq!(s.ids_with_prefix("abcdef01", 3).await.unwrap().len(), 2);
        assert_eq!(
            s.ids_with_prefix("abcdef01-2", 3).await.unwrap(),
            vec!["abcdef01-2222-4000-8000-000000000000"]
        );
        assert!(s.ids_with_prefix("abcdef02", 3).await.unwrap().is_empty());
        assert!(s
            .ids_with_prefix("abcdef01-1111-4000-8000-0000000000001", 3)
            .await
            .unwrap()
            .is_empty());
    }
    done(all).await;
}
