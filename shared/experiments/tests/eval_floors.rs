//! `gdgr eval --quick` holds its accuracy floors. The floors sit a little under what the quick
//! size measured (seed 1, 33 traces per agent; see shared/recognize/MEASUREMENTS.md): a drop
//! below them is a regression of the recognizer, the policy or the simulator.

use std::path::Path;

use gdgr_experiments::policy_eval::{self as eval, Agent, EvalConfig, EvalRow, Mode, TaskSet};
use gdgr_learn::Policy;

fn rows() -> Vec<EvalRow> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/four_rooms");
    let (policy, meta) = Policy::load(&dir).unwrap();
    let maze = gdgr_core::Maze::parse(&meta.map, &meta.maze_ascii).unwrap();
    eval::run(&EvalConfig::quick(1), &policy, &meta, &maze, |_| {}).unwrap()
}

fn find(rows: &[EvalRow], agent: Agent, tasks: TaskSet, mode: Mode, level: f64) -> &EvalRow {
    rows.iter()
        .find(|r| {
            r.agent == agent && r.tasks == tasks && r.mode == mode && r.observability == level
        })
        .unwrap_or_else(|| panic!("no row {agent} {tasks} {mode} {level}"))
}

#[test]
fn quick_evaluation_holds_its_floors() {
    let rows = rows();
    assert_eq!(rows.len(), 4 * 2 * 5 * 3);
    // (agent, tasks, mode, level, floor)
    let ex = |noise| Agent::Expert { noise };
    let (gr_libs, all, gc) = (TaskSet::GrLibs, TaskSet::All, Agent::GcPolicy);
    let floors = [
        (ex(0.0), gr_libs, Mode::Prefix, 1.0, 0.9),
        (ex(0.1), gr_libs, Mode::Prefix, 1.0, 0.9),
        (ex(0.3), gr_libs, Mode::Prefix, 1.0, 0.9),
        (ex(0.1), gr_libs, Mode::Subset, 0.5, 0.9),
        (ex(0.0), all, Mode::Prefix, 1.0, 0.95),
        (ex(0.1), all, Mode::Prefix, 1.0, 0.95),
        (ex(0.3), all, Mode::Prefix, 1.0, 0.95),
        (gc, all, Mode::Prefix, 1.0, 0.95),
        (gc, all, Mode::Prefix, 0.3, 0.9),
        (gc, all, Mode::Subset, 0.5, 0.9),
    ];
    for (agent, tasks, mode, level, floor) in floors {
        let r = find(&rows, agent, tasks, mode, level);
        assert!(
            r.ours.accuracy >= floor,
            "{agent} {tasks} {mode} {level}: accuracy {:.3} < floor {floor}",
            r.ours.accuracy
        );
    }
    for r in &rows {
        // the true model at full observation knows the goal; every metric is a probability
        if r.observability == 1.0 && matches!(r.agent, Agent::Expert { .. }) {
            assert!(r.ceiling.accuracy >= 0.95, "{r:?}");
        }
        for v in [r.ours.accuracy, r.ours.macro_f1, r.ceiling.accuracy] {
            assert!((0.0..=1.0).contains(&v));
        }
        assert!(r.ours.mean_rank >= 1.0);
    }
    // the markdown names every pooled level once
    let md = eval::markdown(&rows);
    assert_eq!(
        md.lines()
            .filter(|l| l.starts_with("| expert") || l.starts_with("| gc"))
            .count(),
        40
    );
}
