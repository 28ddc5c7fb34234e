//! Would a copy of the actor cloned on an observed agent's demonstrations recognize it better?
//! `cargo run --release -p gdgr-experiments --example bc -- <style> [n_learn n_test steps]`
//! (four_rooms; default sac-seed7 30 30 500). The first `n_learn` traces of the shuffled set (the
//! split of `examples/learn`) become demonstrations of the candidate goal they ended within
//! 0.6 m of (hindsight, no label); the GC actor is warm-started and cloned on them
//! (`gdgr_learn::bc`); the other `n_test` traces are recognized at 30/50/70% prefixes with the GC
//! policy alone, the clone alone, and both (the deployed marginal scorer averages its action
//! models). `ZOO_DIR` reads another zoo folder (a tuning set). Development only: nothing here is
//! in the live path.

use std::path::PathBuf;

use gdgr_experiments::zoo_eval::posteriors;
use gdgr_learn::bc::{BcConfig, DemoStep, behaviour_clone};
use gdgr_learn::{Policy, PolicyGoalModel, PolicyMeta, Trainer};
use gdgr_recognize::{GoalModel, RecognizerConfig};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let style = a.first().map_or("sac-seed7", String::as_str).to_string();
    let n_learn: usize = a.get(1).map_or(Ok(30), |s| s.parse())?;
    let n_test: usize = a.get(2).map_or(Ok(30), |s| s.parse())?;
    let steps: usize = a.get(3).map_or(Ok(500), |s| s.parse())?;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let policy_dir = root.join("policies/four_rooms");
    let (policy, meta) = Policy::load(&policy_dir)?;
    let maze = gdgr_core::Maze::builtin("four_rooms")?;
    let zoo = std::env::var("ZOO_DIR").map_or(root.join("tests/data/zoo"), PathBuf::from);
    let set = gdgr_zoo::read_set(&zoo, "four_rooms", &style)?;
    let mut traces: Vec<_> = set.traces.iter().collect();
    traces.shuffle(&mut ChaCha8Rng::seed_from_u64(1));
    anyhow::ensure!(traces.len() >= n_learn + n_test, "{style}: too few traces");
    let (learn, rest) = traces.split_at(n_learn);
    let test = &rest[..n_test];

    let mut demos = Vec::new();
    let mut used = 0;
    for t in learn {
        let obs = t.observations(true, true);
        let Some(last) = obs.last() else { continue };
        let p = [last.state[0], last.state[1]];
        let Some(goal) = t
            .meta
            .goals
            .iter()
            .copied()
            .find(|g| (g[0] - p[0]).hypot(g[1] - p[1]) <= 0.6)
        else {
            continue;
        };
        used += 1;
        demos.extend(obs.iter().filter_map(|o| {
            o.action.map(|action| DemoStep {
                obs: o.state,
                goal,
                action,
            })
        }));
    }
    let t0 = std::time::Instant::now();
    let mut trainer = Trainer::warm_start(
        meta.config.clone(),
        maze.clone(),
        meta.env.clone(),
        1,
        &policy_dir,
        meta.alpha,
    )?;
    let curve = behaviour_clone(
        &mut trainer.sac,
        &demos,
        &BcConfig {
            steps,
            ..BcConfig::default()
        },
    )?;
    println!(
        "{style}: {used} of {n_learn} traces ended at a candidate ({} steps); cloned in {steps} steps, {:.1} s; loss {:?} -> {:?}",
        demos.len(),
        t0.elapsed().as_secs_f64(),
        curve.first(),
        curve.last()
    );
    let clone_meta: PolicyMeta = meta.clone();
    let gc = PolicyGoalModel::new(policy, &meta, maze.clone());
    let bc = PolicyGoalModel::new(trainer.policy(), &clone_meta, maze.clone());
    let cfg = RecognizerConfig::for_observed_agents();
    let variants: [(&str, Vec<&dyn GoalModel>); 3] = [
        ("GC policy", vec![&gc]),
        ("clone", vec![&bc]),
        ("GC + clone", vec![&gc, &bc]),
    ];
    for (name, models) in &variants {
        let mut line = format!("{name:12}");
        for level in [0.3, 0.5, 0.7, 1.0] {
            let mut hits = 0;
            for t in test {
                let goals = t.meta.goal_points();
                let all = t.observations(true, true);
                let k = gdgr_recognize::trace::kept(all.len(), level);
                let p = posteriors(&maze, models, &goals, &all[..k], k == all.len(), &cfg)?;
                let last = p.last().cloned().unwrap_or_default();
                let top = (0..last.len()).fold(0, |b, i| if last[i] > last[b] { i } else { b });
                hits += usize::from(top == t.meta.truth);
            }
            line += &format!(
                "  {:.0}%: {:.3}",
                level * 100.0,
                hits as f64 / test.len() as f64
            );
        }
        println!("{line}");
    }
    Ok(())
}
