//! Domains: decisions recorded per domain, the overview `gdgr domains` lists, and a store written
//! before the `domain_decisions` tree (its one domain four_rooms, no decision) still opening.

mod common;

use common::*;
use gdgr_core::{EnvConfig, Goal, Maze};
use gdgr_store::*;

fn decision(d: DomainId, v: u32, kind: DomainDecisionKind) -> DomainDecision {
    DomainDecision {
        domain: d,
        kind,
        gc_version: v,
        source: None,
        candidates: vec![],
        served: eval(0.95),
        train_updates: 0,
        train_seconds: 0.0,
        decided_in_s: 0.5,
        decided_at_ms: now_ms(),
    }
}

#[test]
fn decisions_and_overview_per_domain() {
    let tmp = TempDir::new("domains");
    let (s, four, v) = store_with_gc(tmp.path());
    let corridor = DomainRecord::new(
        &Maze::parse("corridor", "#####\n#...#\n#####\n").unwrap(),
        &EnvConfig::default(),
    );
    let c = s.put_domain(&corridor).unwrap();
    assert_ne!(c, four);
    // a decision needs its domain's GC version
    let e = s
        .put_domain_decision(&decision(c, 1, DomainDecisionKind::Transfer))
        .unwrap_err();
    assert!(matches!(e, StoreError::UnknownGc { .. }), "{e}");
    let cv = s
        .put_gc_policy(
            c,
            &[9, 9],
            &serde_json::json!({"transfer": true}),
            Some(eval(0.9)),
        )
        .unwrap();
    let mut t = decision(c, cv, DomainDecisionKind::Transfer);
    t.source = Some((four, v));
    t.candidates = vec![CandidateEval {
        domain: four,
        gc_version: v,
        eval: eval(0.2),
    }];
    t.train_updates = 2000;
    s.put_domain_decision(&t).unwrap();
    s.put_domain_decision(&decision(four, v, DomainDecisionKind::Imported))
        .unwrap();
    // a bad measurement is refused, naming it
    let mut bad = t.clone();
    bad.served.success_rate = 2.0;
    assert!(
        s.put_domain_decision(&bad)
            .unwrap_err()
            .to_string()
            .contains("success rate")
    );
    s.put_goal_eval(&GoalEval::new(c, cv, Goal([1.0, 0.0]), eval(1.0), 0.1))
        .unwrap();
    let o = s.domain_overview().unwrap();
    assert_eq!(o.len(), 2);
    let oc = o.iter().find(|d| d.record.id == c).unwrap();
    assert_eq!(oc.decision.as_ref(), Some(&t));
    assert_eq!(oc.gc.as_ref().map(|g| g.version), Some(cv));
    assert_eq!(oc.goal_evals, 1);
    let of = o.iter().find(|d| d.record.id == four).unwrap();
    assert_eq!(
        of.decision.as_ref().map(|d| d.kind),
        Some(DomainDecisionKind::Imported)
    );
    assert_eq!(of.goal_evals, 0);
    drop(s);
    // durable, and a check finds nothing wrong
    let s = Store::open(tmp.path()).unwrap();
    assert_eq!(s.domain_decision(c).unwrap(), Some(t));
    drop(s);
    let r = Store::check(tmp.path()).unwrap();
    assert!(r.problems.is_empty() && r.undecodable.is_empty(), "{r:?}");
    assert!(r.unknown_trees.is_empty(), "{:?}", r.unknown_trees);
}

/// A store written before `domain_decisions` existed: the tree and its ledger count absent.
/// It opens, its domain and policy are there, without a decision.
#[test]
fn a_store_written_before_domain_decisions_opens() {
    let tmp = TempDir::new("domains-old");
    {
        let (s, _, _) = store_with_gc(tmp.path());
        s.flush().unwrap();
    }
    {
        let db = open_raw(tmp.path()).unwrap();
        db.drop_tree("domain_decisions").unwrap();
        db.open_tree("meta")
            .unwrap()
            .remove(b"count/domain_decisions")
            .unwrap();
        db.flush().unwrap();
        let f = tmp.path().join(LEDGER_FILE);
        let mut l: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
        l["counts"]
            .as_object_mut()
            .unwrap()
            .remove("domain_decisions");
        std::fs::write(&f, l.to_string()).unwrap();
    }
    let s = Store::open(tmp.path()).unwrap();
    let o = s.domain_overview().unwrap();
    assert_eq!(o.len(), 1);
    assert_eq!(o[0].record.name, "four_rooms");
    assert!(o[0].gc.is_some() && o[0].decision.is_none());
}
