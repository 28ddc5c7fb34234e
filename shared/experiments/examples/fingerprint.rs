//! How much of a policy agent's ceiling is its network's fingerprint? Exact Bayes on the
//! actions of a `sac-*` zoo set (every action, no robustness) with the agent's own policy at
//! its action spread times 1, 1.5, 2 and 4, and with our shipped GC policy at the same scales:
//! prefix accuracy at 10/30/50/70%.
//! `cargo run --release -p gdgr-experiments --example fingerprint -- [style]` (default
//! sac-seed7; `AGENT_POLICY` and `ZOO_DIR` as for `examples/zoo`). Development only.

use std::path::PathBuf;

use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::GoalModel;

fn main() -> anyhow::Result<()> {
    let style = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "sac-seed7".to_string());
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let maze = gdgr_core::Maze::builtin("four_rooms")?;
    let load = |dir: PathBuf| -> anyhow::Result<PolicyGoalModel> {
        let (p, m) = Policy::load(dir)?;
        Ok(PolicyGoalModel::new(p, &m, maze.clone()))
    };
    let agent = load(
        std::env::var("AGENT_POLICY")
            .map(PathBuf::from)
            .unwrap_or(root.join("policies/zoo_sac_seed7")),
    )?;
    let ours = load(root.join("policies/four_rooms"))?;
    let zoo = std::env::var("ZOO_DIR").map_or(root.join("tests/data/zoo"), PathBuf::from);
    let set = gdgr_zoo::read_set(&zoo, "four_rooms", &style)?;
    let scales = [1.0f32, 1.5, 2.0, 4.0];
    let levels = [0.1, 0.3, 0.5, 0.7];
    for (name, m) in [("agent's own policy", &agent), ("our GC policy", &ours)] {
        // hits[scale][level]
        let mut hits = vec![vec![0usize; levels.len()]; scales.len()];
        for t in &set.traces {
            let goals: Vec<[f32; 2]> = t.meta.goals.clone();
            let n = goals.len();
            let mut cum = vec![0.0f64; n * scales.len()];
            let mut buf = vec![0.0f32; n * scales.len()];
            let len = t.states.len();
            for (i, (s, a)) in t.states.iter().zip(&t.actions).enumerate() {
                m.action_log_likelihood_scaled(*s, *a, &goals, &scales, &mut buf)?;
                cum.iter_mut().zip(&buf).for_each(|(c, l)| *c += *l as f64);
                for (li, l) in levels.iter().enumerate() {
                    if i + 1 == ((len as f64 * l).ceil() as usize).clamp(1, len) {
                        for k in 0..scales.len() {
                            let best = (0..n)
                                .max_by(|&x, &y| {
                                    cum[x * scales.len() + k].total_cmp(&cum[y * scales.len() + k])
                                })
                                .unwrap();
                            hits[k][li] += usize::from(best == t.meta.truth);
                        }
                    }
                }
            }
        }
        for (k, s) in scales.iter().enumerate() {
            let acc: Vec<String> = hits[k]
                .iter()
                .map(|h| format!("{:.3}", *h as f64 / set.traces.len() as f64))
                .collect();
            println!("{style} {name:>18} spread x{s}: {}", acc.join(" / "));
        }
    }
    Ok(())
}
