//! Development diagnostic: for each trace of one zoo set, at one prefix level, the posterior of
//! ours (with and without the action stream) beside the truth, for the cases ours gets wrong.
//! `cargo run --release -p gdgr-experiments --example why -- <map/style> <level>`;
//! `ZOO_DIR` picks the zoo folder (default tests/data/zoo); `RHO` overrides the detour prior
//! (`marginal.subgoal_prior`).

use std::path::PathBuf;

use gdgr_experiments::zoo_eval;
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::{GoalModel, RecognizerConfig};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (map, style) = args[0].split_once('/').expect("map/style");
    let level: f64 = args[1].parse()?;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = std::env::var("ZOO_DIR")
        .map(PathBuf::from)
        .unwrap_or(root.join("tests/data/zoo"));
    let set = gdgr_zoo::read_set(&dir, map, style)?;
    let maze = gdgr_core::Maze::load(map)?;
    let (policy, meta) = Policy::load(root.join("policies/four_rooms"))?;
    let gc = PolicyGoalModel::new(policy, &meta, maze.clone());
    let models: Vec<&dyn GoalModel> = vec![&gc];
    let mut cfg = RecognizerConfig::for_observed_agents();
    if let Ok(v) = std::env::var("RHO") {
        cfg.marginal.subgoal_prior = v.parse()?;
    }
    let mut off = cfg.clone();
    off.marginal.actions = false;
    let subset = std::env::var("SUBSET").is_ok();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    for (i, t) in set.traces.iter().enumerate() {
        let goals = t.meta.goal_points();
        let obs = t.observations(true, true);
        let k = ((obs.len() as f64 * level).ceil() as usize).clamp(1, obs.len());
        // `SUBSET=1`: a sorted random subset of k rows instead of the prefix (as `gdgr eval`'s
        // subset mode), every case printed with the last row's distance to the truth.
        let view: Vec<_> = if subset {
            let mut idx = rand::seq::index::sample(&mut rng, obs.len(), k).into_vec();
            idx.sort_unstable();
            idx.iter().map(|&j| obs[j]).collect()
        } else {
            obs[..k].to_vec()
        };
        // The whole trace ended (as `gdgr eval` scores full observation): end evidence too.
        let ended = if subset { false } else { k == obs.len() };
        let p = zoo_eval::posteriors(&maze, &models, &goals, &view, ended, &cfg)?;
        let q = zoo_eval::posteriors(&maze, &models, &goals, &view, ended, &off)?;
        if subset {
            let last = view.last().unwrap().state;
            let tg = goals[t.meta.truth].0;
            let pl = p.last().unwrap();
            let second = (0..goals.len())
                .filter(|&g| g != t.meta.truth)
                .max_by(|&a, &b| pl[a].total_cmp(&pl[b]))
                .unwrap();
            println!(
                "#{i} truth ({:.1},{:.1}) runner-up ({:.1},{:.1}) {:.3} n {} k {}",
                tg[0],
                tg[1],
                goals[second].0[0],
                goals[second].0[1],
                pl[second],
                obs.len(),
                view.len()
            );
            println!(
                "#{i} p_truth {:.3} max {:.3} noact {:.3} last ({:.1},{:.1}) d_truth {:.2} speed {:.2}",
                pl[t.meta.truth],
                pl.iter().copied().fold(0.0, f64::max),
                q.last().unwrap()[t.meta.truth],
                last[0],
                last[1],
                ((last[0] - tg[0]).powi(2) + (last[1] - tg[1]).powi(2)).sqrt(),
                (last[2].powi(2) + last[3].powi(2)).sqrt()
            );
            continue;
        }
        let p = p.last().unwrap();
        let q = q.last().unwrap();
        let am = gdgr_recognize::math::argmax;
        if am(p) != t.meta.truth {
            let f = |v: &[f64]| {
                v.iter()
                    .map(|x| format!("{x:.2}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            let gs: Vec<String> = goals
                .iter()
                .map(|g| format!("({:.1},{:.1})", g.0[0], g.0[1]))
                .collect();
            println!(
                "#{i} ll {:.2} k {k} truth {} start ({:.1},{:.1}) goals {}\n   ours  {}\n   noact {}",
                -p[t.meta.truth].max(1e-300).ln(),
                t.meta.truth,
                obs[0].state[0],
                obs[0].state[1],
                gs.join(" "),
                f(p),
                f(q)
            );
        }
    }
    Ok(())
}
