//! `gdgr eval --domains`' measurement: the goal-set distribution relative to the maze (path
//! distances, separated sets), the intervals and the split of a shortfall, and a small run over
//! two domains (four_rooms with the shipped policy, two_corridors with the transferable one).

use std::path::Path;

use gdgr_core::{Cell, Maze};
use gdgr_experiments::domain_eval::{self, DomainEvalConfig, DomainPolicy, diff_half_width};
use gdgr_experiments::policy_eval::{Mode, PathDistances, separated_set, separation_cells};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn corridors() -> Maze {
    Maze::from_file(&root().join("config/mazes/two_corridors.txt")).unwrap()
}

#[test]
fn path_distances_follow_the_corridors_not_the_straight_line() {
    let m = corridors();
    let p = PathDistances::new(&m);
    // a ring of 16 cells: the far side is 8 steps around, whichever way
    assert_eq!(p.diameter(), 8);
    assert_eq!(p.get(Cell::new(1, 1), Cell::new(1, 1)), 0);
    assert_eq!(p.get(Cell::new(1, 1), Cell::new(7, 3)), 8);
    assert_eq!(p.get(Cell::new(1, 1), Cell::new(7, 1)), 6);
    // (4,1) and (4,3) are 2 rows apart, with a wall between: around by one end
    assert_eq!(p.get(Cell::new(4, 1), Cell::new(4, 3)), 8);
    assert_eq!(p.get(Cell::new(4, 1), Cell::new(4, 2)), u32::MAX, "a wall");
    let four = PathDistances::new(&Maze::builtin("four_rooms").unwrap());
    assert!(four.diameter() > p.diameter());
    assert_eq!(separation_cells(&p, 0.25), 2);
    assert_eq!(
        separation_cells(&p, 0.0),
        1,
        "never 0: goals are distinct cells"
    );
}

#[test]
fn separated_sets_keep_their_distance_in_every_maze_and_refuse_when_they_cannot() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for m in [
        corridors(),
        Maze::builtin("medium").unwrap(),
        Maze::builtin("four_rooms").unwrap(),
    ] {
        let p = PathDistances::new(&m);
        let sep = separation_cells(&p, 0.25);
        for k in [3, 5] {
            for _ in 0..50 {
                let (start, goals) = separated_set(&m, &p, k, 0.25, &mut rng).unwrap();
                assert_eq!(goals.len(), k);
                let all: Vec<Cell> = std::iter::once(start).chain(goals).collect();
                for (i, a) in all.iter().enumerate() {
                    for b in &all[i + 1..] {
                        assert!(p.get(*a, *b) >= sep, "{} {a} {b}", m.name());
                    }
                }
            }
        }
    }
    // 9 cells pairwise 2 apart do not fit a ring of 16
    let m = corridors();
    let e = separated_set(&m, &PathDistances::new(&m), 8, 0.25, &mut rng)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("two_corridors") && e.contains("too small"),
        "{e}"
    );
}

#[test]
fn the_interval_resolves_a_shortfall_of_five_points_at_the_full_size() {
    let h = diff_half_width(0.5, domain_eval::FULL_TRACES, 0.5, domain_eval::FULL_TRACES);
    assert!(h < 0.05 && h > 0.045, "{h}");
    // a quarter of the traces: twice as wide
    let q = diff_half_width(0.5, 200, 0.5, 200);
    assert!((q / h - 2.0).abs() < 1e-9);
    assert_eq!(diff_half_width(1.0, 10, 0.0, 10), 0.0);
}

#[test]
fn a_small_run_compares_each_domain_with_four_rooms_on_the_same_cells() {
    let four = DomainPolicy::load(&root().join("policies/four_rooms")).unwrap();
    let reference = four.domain;
    let mut transfer = DomainPolicy::load(&root().join("policies/transfer")).unwrap();
    // the transferable policy on two_corridors, as the store serves it there
    let m = corridors();
    transfer.policy = transfer.policy.for_maze(&m);
    transfer.domain = gdgr_core::dynamics_hash(&m, &transfer.meta.env);
    transfer.maze = m;
    let cfg = DomainEvalConfig {
        traces: 2,
        ..DomainEvalConfig::quick(1)
    };
    let rows = domain_eval::run(&cfg, &[four, transfer], reference, |_, _| {}).unwrap();
    let (f, c): (Vec<_>, Vec<_>) = rows.iter().partition(|r| r.map == "four_rooms");
    assert_eq!(f.len(), c.len());
    assert!(!c.is_empty());
    for r in &f {
        assert_eq!(r.shortfall().0, 0.0, "four_rooms against itself");
        assert_eq!(r.recognizer_share().0, 0.0);
        assert_eq!(r.row.ours.n, 2);
    }
    for r in &c {
        assert_eq!((r.diameter, r.separation), (8, 2));
        let four = r
            .four_rooms
            .as_ref()
            .expect("four_rooms' row for every cell");
        assert_eq!((four.agent, four.mode), (r.row.agent, r.row.mode));
        let (s, h) = r.shortfall();
        assert!((s - (four.ours.accuracy - r.row.ours.accuracy)).abs() < 1e-12);
        assert!(h.is_finite() && h >= 0.0);
        // the shortfall is the maze's share plus the recognizer's
        assert!((s - r.maze_share() - r.recognizer_share().0).abs() < 1e-12);
        assert!(r.row.ours_calibration.log_loss.is_finite());
    }
    // full observation sees every step; a 10% prefix sees fewer
    let obs = |l: f64| {
        c.iter()
            .find(|r| r.row.mode == Mode::Prefix && r.row.observability == l)
            .unwrap()
            .row
            .mean_observed
    };
    assert!(obs(0.1) < obs(1.0));
    let md = domain_eval::markdown(&rows);
    assert!(
        md.contains("two_corridors (8, 2)") && md.contains("±"),
        "{md}"
    );
    let csv = domain_eval::csv(&rows);
    assert_eq!(csv.lines().count(), rows.len() + 1);
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .contains("recognizer_share_ci95")
    );
}
