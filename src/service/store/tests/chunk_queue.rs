//! Tests of the chunk queue and the node registry.

use super::*;

pub(super) async fn chunks_are_served_in_fair_virtual_time_across_studies(backend: Backend) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        let mut studies = Vec::new();
        for _ in 0..2 {
            s.insert(new(None), 10).await.unwrap();
            studies.push(
                s.claim_study("c", lease(), 3, Lane::Normal)
                    .await
                    .unwrap()
                    .unwrap(),
            );
        }
        let plan = |n: i64, sims: u64| -> Vec<NewChunk> {
            (0..n)
                .map(|i| NewChunk {
                    idx: i,
                    tasks: format!("[{i}]"),
                    simulations: sims,
                })
                .collect()
        };
        // A big study of 6 chunks of 10, then a small one of 2 chunks of 10.
        let (big, small) = (&studies[0], &studies[1]);
        s.ensure_batch(&big.id, c("c", big.attempts), 0, "b", &plan(6, 10), false)
            .await
            .unwrap();
        let first = s
            .claim_chunk("w", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((first.study_id.as_str(), first.idx), (big.id.as_str(), 0));
        s.ensure_batch(
            &small.id,
            c("c", small.attempts),
            0,
            "s",
            &plan(2, 10),
            false,
        )
        .await
        .unwrap();
        let order: Vec<(bool, i64)> = {
            let mut v = Vec::new();
            while let Some(ch) = s.claim_chunk("w", lease(), 3, Lane::Normal).await.unwrap() {
                v.push((ch.study_id == small.id, ch.idx));
            }
            v
        };
        // The small study's chunks interleave with the big one's instead of waiting
        // behind all five.
        assert_eq!(
            order,
            vec![
                (false, 1),
                (true, 0),
                (false, 2),
                (true, 1),
                (false, 3),
                (false, 4),
                (false, 5)
            ]
        );
    }
    done(all).await;
}

pub(super) async fn chunks_are_claimed_once_renewed_fenced_and_reused(backend: Backend) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        s.insert(new(None), 10).await.unwrap();
        let st = s
            .claim_study("c", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        let coord = c("c", st.attempts);
        let plan: Vec<NewChunk> = (0..3)
            .map(|i| NewChunk {
                idx: i,
                tasks: format!("[{i}]"),
                simulations: 2,
            })
            .collect();
        assert!(s
            .ensure_batch(&st.id, coord, 0, "d", &plan, false)
            .await
            .unwrap());
        // A rerun finds the batch planned (even when it would split it otherwise);
        // other tasks under the same batch number are refused.
        assert!(!s
            .ensure_batch(&st.id, coord, 0, "d", &plan[..1], false)
            .await
            .unwrap());
        assert!(s
            .ensure_batch(&st.id, coord, 0, "other", &plan, false)
            .await
            .is_err());
        assert_eq!(s.chunks_of(&st.id).await.unwrap().len(), 3);

        let c0 = s
            .claim_chunk("w1", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        let c1 = s
            .claim_chunk("w2", now_ms() - 1, 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((c0.idx, c1.idx), (0, 1));
        let w1 = c("w1", c0.attempts);
        assert_eq!(
            s.renew_chunk(c0.seq, w1, lease(), 1).await.unwrap(),
            Liveness::Continue
        );
        // c1's lease expired: w3 takes it over, w2 can no longer finish it.
        let c1b = s
            .claim_chunk("w3", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((c1b.seq, c1b.attempts), (c1.seq, 2));
        let out = |o: &str| ChunkOutcome::Done { output: o.into() };
        assert!(!s
            .finish_chunk(c1.seq, c("w2", c1.attempts), &out("[\"stale\"]"))
            .await
            .unwrap());
        assert!(s
            .finish_chunk(c1b.seq, c("w3", c1b.attempts), &out("[\"b\"]"))
            .await
            .unwrap());
        assert!(s.finish_chunk(c0.seq, w1, &out("[\"a\"]")).await.unwrap());
        let state = s.batch_state(&st.id, 0).await.unwrap();
        assert_eq!((state.total, state.done, state.complete()), (3, 2, false));
        assert_eq!(s.chunk_progress(&st.id).await.unwrap(), 4);
        // Out of attempts (cap 1 here): an expired chunk fails instead of being retried.
        let c2 = s
            .claim_chunk("w9", now_ms() - 1, 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert!(s
            .claim_chunk("w1", lease(), 1, Lane::Normal)
            .await
            .unwrap()
            .is_none());
        s.reap_expired(1).await.unwrap();
        let st2 = s.batch_state(&st.id, 0).await.unwrap();
        let Some(ChunkEnd::Failed { idx: i, error: e }) = st2.ended.clone() else {
            panic!("{st2:?}")
        };
        assert_eq!(i, c2.idx);
        assert!(e.contains("gave up after 1 attempts: node w9"), "{e}");
        writer!(s, |db| sqlx::query(
            "UPDATE chunks SET status = 'queued', attempts = 0 WHERE seq = $1"
        )
        .bind(c2.seq)
        .execute(db)
        .await
        .unwrap()
        .rows_affected());
        let c2 = s
            .claim_chunk("w1", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert!(s
            .requeue_chunk(c2.seq, c("w1", c2.attempts), false)
            .await
            .unwrap());
        let c2 = s
            .claim_chunk("w1", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(c2.attempts, 1);
        assert!(s
            .finish_chunk(c2.seq, c("w1", c2.attempts), &out("[\"c\"]"))
            .await
            .unwrap());
        assert!(s.batch_state(&st.id, 0).await.unwrap().complete());
        let outs = s.batch_outputs(&st.id, 0).await.unwrap();
        assert_eq!(
            outs,
            vec![
                (0, "[\"a\"]".to_string()),
                (1, "[\"b\"]".to_string()),
                (2, "[\"c\"]".to_string())
            ]
        );
        let info = s.chunks_of(&st.id).await.unwrap();
        assert_eq!(info[1].node_id.as_deref(), Some("w3"));
        // Cancel reaches a running chunk through its heartbeat.
        s.ensure_batch(&st.id, coord, 1, "d1", &plan[..1], false)
            .await
            .unwrap();
        let ch = s
            .claim_chunk("w1", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        s.request_cancel(&st.id).await.unwrap();
        assert_eq!(
            s.renew_chunk(ch.seq, c("w1", ch.attempts), lease(), 0)
                .await
                .unwrap(),
            Liveness::Stop
        );
        // Ending the study cancels waiting chunks and drops stored outputs.
        s.finish(&st.id, coord, &Outcome::Cancelled)
            .await
            .unwrap()
            .unwrap();
        assert!(s.batch_outputs(&st.id, 0).await.is_err());
        assert_eq!(
            s.batch_state(&st.id, 1).await.unwrap().ended,
            Some(ChunkEnd::Cancelled { idx: 0 }),
            "a chunk cancelled with its study is told apart from a failed one"
        );
        assert!(s.delete(&st.id).await.unwrap());
        assert!(s.chunks_of(&st.id).await.unwrap().is_empty());
    }
    done(all).await;
}

pub(super) async fn nodes_register_heartbeat_and_show_their_work(backend: Backend) {
    let all = stores(backend).await;
    for (s, ..) in &all {
        let info = NodeInfo {
            id: "node-1".into(),
            name: "w".into(),
            host: "h".into(),
            pid: 7,
            role: "worker".into(),
            slots: 2,
            version: "0".into(),
        };
        s.register_node(&info).await.unwrap();
        s.node_heartbeat("node-1").await.unwrap();
        s.insert(new(None), 10).await.unwrap();
        let st = s
            .claim_study("node-1", lease(), 3, Lane::Normal)
            .await
            .unwrap()
            .unwrap();
        let nodes = s.nodes(now_ms() - 60_000).await.unwrap();
        assert_eq!(nodes.len(), 1);
        assert_eq!(nodes[0].studies, vec![st.id.clone()]);
        s.node_stopped("node-1").await.unwrap();
        assert!(s.nodes(now_ms() - 60_000).await.unwrap()[0]
            .stopped_at
            .is_some());
    }
    done(all).await;
}
