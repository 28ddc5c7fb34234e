//! DomainAdaptationPhase in process (`gdgr_adapt::domain_adaptation`): a known domain is a cache
//! hit without rollouts; a new domain is measured against every stored policy and decided by
//! the thresholds, the decision and measurements stored so that the next call is a cache hit;
//! training for a domain really learns (its measured success rises).

use std::path::PathBuf;

use gdgr_adapt::{AdaptConfig, Adapter, domain_adaptation, evaluate_domain};
use gdgr_core::{EnvConfig, Maze};
use gdgr_learn::FineTuneSpec;
use gdgr_store::{DomainDecisionKind, Store};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn temp_store(name: &str) -> (tempfile::TempDir, Store) {
    let tmp = tempfile::Builder::new()
        .prefix(&format!("gdgr-adapt-domain-{name}-"))
        .tempdir()
        .unwrap();
    let s = Store::open(tmp.path().join("store")).unwrap();
    (tmp, s)
}

/// A small budget: the test runs in seconds on 2 cores.
fn tiny() -> AdaptConfig {
    AdaptConfig {
        domain_eval_goals: 6,
        domain_eval_starts: 4,
        domain_transfer_updates: 300,
        domain_scratch_updates: 300,
        domain_learning_starts: 256,
        domain_num_envs: 4,
        domain_buffer_size: 20_000,
        eval_max_steps: 300,
        // the stored policies only (the transferable candidate has its own tests)
        domain_candidates: Vec::new(),
        ..AdaptConfig::default()
    }
}

fn corridors() -> Maze {
    Maze::from_file(&root().join("config/mazes/two_corridors.txt")).unwrap()
}

#[test]
fn a_known_domain_is_a_cache_hit_and_a_new_one_is_decided_by_measurement_once() {
    let (_tmp, store) = temp_store("decide");
    let a = Adapter::domain_adaptation(
        &store,
        &root().join("policies/four_rooms"),
        AdaptConfig::default(),
    )
    .unwrap();
    // the imported policy's domain: a cache hit, its decision recorded as imported
    let four = domain_adaptation(&store, &a.maze, &a.env, &tiny(), &mut |_| {}).unwrap();
    assert!(four.cache_hit && four.eval_episodes == 0, "{four:?}");
    assert_eq!(four.domain, a.domain);
    assert_eq!(
        four.decision.as_ref().map(|d| d.kind),
        Some(DomainDecisionKind::Imported)
    );
    // a new maze: the four_rooms policy measured zero-shot, then the thresholds decide
    let maze = corridors();
    for (serve, transfer, want) in [
        (0.0, 0.0, DomainDecisionKind::ZeroShot),
        (1.0, 0.0, DomainDecisionKind::Transfer),
    ] {
        let (_tmp, store) = temp_store("decide-each");
        Adapter::domain_adaptation(&store, &root().join("policies/four_rooms"), tiny()).unwrap();
        let cfg = AdaptConfig {
            domain_serve_success: serve,
            domain_transfer_success: transfer,
            ..tiny()
        };
        let o = domain_adaptation(&store, &maze, &EnvConfig::default(), &cfg, &mut |_| {}).unwrap();
        assert!(!o.cache_hit);
        let d = o.decision.clone().unwrap();
        assert_eq!(d.candidates.len(), 1, "{d:?}");
        assert_eq!(d.candidates[0].domain, a.domain);
        assert_eq!(d.candidates[0].eval.episodes, 24);
        assert!(o.eval_episodes >= 24);
        // a trained policy serves only if it measures at least as well as the candidate
        match d.kind {
            DomainDecisionKind::ZeroShot => {
                assert_eq!(d.served, d.candidates[0].eval);
                assert!(want == DomainDecisionKind::ZeroShot || d.train_updates > 0);
            }
            k => {
                assert_eq!(k, want);
                assert_eq!(d.train_updates, 300);
                assert!(d.served.success_rate >= d.candidates[0].eval.success_rate);
                assert_eq!(d.source, Some((a.domain, a.gc_version)));
            }
        }
        // stored: the next call is a cache hit with the same decision, no rollouts
        let again =
            domain_adaptation(&store, &maze, &EnvConfig::default(), &cfg, &mut |_| {}).unwrap();
        assert!(again.cache_hit && again.eval_episodes == 0);
        assert_eq!(again.decision, Some(d.clone()));
        assert_eq!(again.gc_version, o.gc_version);
        // the domain's policy names the domain: goals can be adapted on it
        let served = Adapter::for_domain(&store, _tmp.path(), o.domain, tiny()).unwrap();
        assert_eq!(served.maze.to_ascii(), maze.to_ascii());
        assert_eq!(served.gc_version, o.gc_version);
    }
}

/// Training for a domain learns: from random weights on the corridor maze, the measured success
/// on the same evaluation goals rises from (near) nothing.
#[test]
fn training_for_a_domain_raises_its_measured_success() {
    let maze = corridors();
    let env = EnvConfig::default();
    let cfg = AdaptConfig {
        domain_eval_goals: 10,
        domain_eval_starts: 4,
        eval_max_steps: 300,
        ..AdaptConfig::default()
    };
    let learner = gdgr_learn::LearnerConfig::fast();
    let run = |updates| {
        let spec = FineTuneSpec {
            updates,
            learning_starts: 1000,
            num_envs: 8,
            buffer_size: 100_000,
            seed: 3,
        };
        let (p, meta, _) =
            gdgr_learn::train_for_domain(None, &learner, &maze, &env, &spec, &mut |_| {}).unwrap();
        assert_eq!(
            meta.dynamics_hash,
            format!("{:016x}", gdgr_core::dynamics_hash(&maze, &env))
        );
        evaluate_domain(&p, &maze, &env, &cfg, 11).unwrap()
    };
    let before = run(1);
    let after = run(LEARN_UPDATES);
    eprintln!(
        "from scratch on two_corridors: success {:.2} after 1 update, {:.2} after {LEARN_UPDATES}",
        before.success_rate, after.success_rate
    );
    assert!(
        after.success_rate >= before.success_rate + 0.3,
        "success {:.2} -> {:.2}",
        before.success_rate,
        after.success_rate
    );
}

const LEARN_UPDATES: u64 = 4000;

/// The transferable policy is a candidate of every new domain: imported as the policy of its own
/// domain the first time, it serves a held-out maze zero-shot, and the served policy reads that
/// maze's walls (its metadata names the domain, its input is local).
#[test]
fn the_transferable_candidate_serves_a_held_out_maze_zero_shot() {
    let (tmp, store) = temp_store("candidate");
    let transfer = root().join(gdgr_learn::TRANSFER_POLICY_DIR);
    let cfg = AdaptConfig {
        domain_candidates: vec![transfer.display().to_string()],
        ..tiny()
    };
    // a store with the primary policy only, as an earlier run left it
    let primary =
        Adapter::domain_adaptation(&store, &root().join("policies/four_rooms"), tiny()).unwrap();
    assert_eq!(store.domains().unwrap().len(), 1);
    let medium = Maze::builtin("medium").unwrap();
    let o = domain_adaptation(&store, &medium, &EnvConfig::default(), &cfg, &mut |_| {}).unwrap();
    let d = o.decision.clone().unwrap();
    // both measured; the transferable one (its own domain, imported now) serves as it is
    assert_eq!(d.candidates.len(), 2, "{d:?}");
    assert_eq!(store.domains().unwrap().len(), 3);
    let (_, tmeta) = gdgr_learn::Policy::load(&transfer).unwrap();
    let tdomain = gdgr_store::DomainRecord::new(
        &Maze::parse(&tmeta.map, &tmeta.maze_ascii).unwrap(),
        &tmeta.env,
    )
    .id;
    assert_eq!(d.kind, DomainDecisionKind::ZeroShot, "{d:?}");
    assert_eq!(d.source.map(|s| s.0), Some(tdomain));
    let four = d
        .candidates
        .iter()
        .find(|c| c.domain == primary.domain)
        .unwrap();
    assert!(d.served.success_rate >= 0.8, "{d:?}");
    assert!(d.served.success_rate > four.eval.success_rate, "{d:?}");
    // the domain's policy loads for medium with the local input
    let served = Adapter::for_domain(&store, tmp.path(), o.domain, cfg.clone()).unwrap();
    assert_eq!(served.maze.to_ascii(), medium.to_ascii());
    match &served.gc.encoder {
        gdgr_learn::Encoder::Local(l) => assert_eq!(l.maze().to_ascii(), medium.to_ascii()),
        other => panic!("the served policy has the local input, not {other:?}"),
    }
    // the next call is a cache hit, and the candidate is not imported twice
    let again =
        domain_adaptation(&store, &medium, &EnvConfig::default(), &cfg, &mut |_| {}).unwrap();
    assert!(again.cache_hit);
    let large = Maze::builtin("large").unwrap();
    domain_adaptation(&store, &large, &EnvConfig::default(), &cfg, &mut |_| {}).unwrap();
    assert_eq!(store.domains().unwrap().len(), 4);
    // a configured folder without a policy is an error naming it
    let bad = AdaptConfig {
        domain_candidates: vec!["/nonexistent/policy_folder".into()],
        ..tiny()
    };
    let e = domain_adaptation(
        &store,
        &Maze::builtin("empty").unwrap(),
        &EnvConfig::default(),
        &bad,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("/nonexistent/policy_folder"), "{e}");
}

/// A binary run away from the repository has no `policies/transfer` folder: the default
/// candidate is then the copy compiled into it, the same bytes (importing the repository's
/// folder afterwards adds no version), and it serves a held-out maze as the folder does.
#[test]
fn the_default_candidate_is_the_compiled_transfer_policy_when_its_folder_is_missing() {
    // cargo runs this test in shared/adapt, where the relative default folder is absent
    assert!(
        !std::path::Path::new(gdgr_learn::TRANSFER_POLICY_DIR)
            .join("policy.json")
            .exists(),
        "the test needs a working directory without {}",
        gdgr_learn::TRANSFER_POLICY_DIR
    );
    let (_tmp, store) = temp_store("compiled");
    let cfg = AdaptConfig {
        domain_candidates: AdaptConfig::default().domain_candidates,
        ..tiny()
    };
    assert_eq!(cfg.domain_candidates, [gdgr_learn::TRANSFER_POLICY_DIR]);
    Adapter::domain_adaptation(&store, &root().join("policies/four_rooms"), tiny()).unwrap();
    let medium = Maze::builtin("medium").unwrap();
    let o = domain_adaptation(&store, &medium, &EnvConfig::default(), &cfg, &mut |_| {}).unwrap();
    let d = o.decision.clone().unwrap();
    assert_eq!(d.candidates.len(), 2, "{d:?}");
    assert_eq!(d.kind, DomainDecisionKind::ZeroShot, "{d:?}");
    assert!(d.served.success_rate >= 0.8, "{d:?}");
    let (tdomain, tversion) = d.source.unwrap();
    // the repository's folder is the same policy: no second version
    let folder = Adapter::domain_adaptation(
        &store,
        &root().join(gdgr_learn::TRANSFER_POLICY_DIR),
        tiny(),
    )
    .unwrap();
    assert_eq!((folder.domain, folder.gc_version), (tdomain, tversion));
    assert_eq!(store.gc_policies(tdomain).unwrap().len(), 1);
}
