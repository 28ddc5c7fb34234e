//! Train (or resume) a goal-conditioned SAC+HER policy and export it once it is good enough.
//!
//! cargo run --release -p gdgr-learn --example train -- \
//!     --preset fast --map four_rooms --seed 1 --updates 300000 \
//!     --run-dir runs/four_rooms_fast --target 0.9 --export policies/four_rooms
//!
//! Options: --config FILE (default config/learner.toml; preset table read from it),
//! --preset NAME, --map NAME, --seed N, --updates N (total to reach), --run-dir DIR,
//! --resume (continue DIR's newest checkpoint), --target RATE (stop at an evaluation with at
//! least this success rate; 0 = never), --export DIR (write the policy there when the target is
//! met, or at the end), --goal X,Y (goal-directed training on one fixed goal), --eval-seed N,
//! --set KEY=VALUE (override a config field, TOML syntax; repeatable), --train-mazes LIST
//! (train across the maze of --map and these too, `gdgr_learn::mazes::maze_list` syntax: built-in
//! names, files, gen:A-B; needs input = "local"; --map may be gen:N too).
//!
//! The shipped transferable policy (policies/transfer):
//!
//! nice -n 10 cargo run --release -p gdgr-learn --example train -- \
//!     --preset transfer --map gen:1 --train-mazes gen:2-20,four_rooms,empty,obstacles \
//!     --seed 1 --updates 30000 --run-dir runs/transfer --export policies/transfer

use std::time::Instant;

use gdgr_core::{EnvConfig, GoalMode};
use gdgr_learn::{Event, InlineEnvs, LearnerConfig, Schedule, Trainer, train};

fn arg(args: &[String], name: &str) -> Option<String> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    // Recorded in run and policy metadata in its reproducible form.
    let command = format!(
        "cargo run --release -p gdgr-learn --example train -- {}",
        args[1..].join(" ")
    );
    let preset = arg(&args, "--preset").unwrap_or_else(|| "fast".into());
    let config = arg(&args, "--config").unwrap_or_else(|| "config/learner.toml".into());
    let map = arg(&args, "--map").unwrap_or_else(|| "four_rooms".into());
    let seed: u64 = arg(&args, "--seed")
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(1);
    let updates: u64 = arg(&args, "--updates")
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(300_000);
    let target: f32 = arg(&args, "--target")
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(0.0);
    let run_dir = arg(&args, "--run-dir");
    let export = arg(&args, "--export");
    let resume = args.iter().any(|a| a == "--resume");

    let mut trainer = if resume {
        let dir = run_dir.clone().ok_or("--resume needs --run-dir")?;
        eprintln!("resuming {dir}");
        let t = Trainer::resume(&dir)?;
        let first = t.command().unwrap_or("").to_string();
        t.with_command(if first.is_empty() {
            command.clone()
        } else {
            format!("{first} ; then: {command}")
        })
    } else {
        let mut cfg = if std::path::Path::new(&config).exists() {
            LearnerConfig::load(&config, &preset)?
        } else {
            LearnerConfig::preset(&preset)?
        };
        if let Some(s) = arg(&args, "--eval-seed") {
            cfg.eval_seed = s.parse()?;
        }
        let sets: Vec<String> = args
            .iter()
            .enumerate()
            .filter(|(_, a)| *a == "--set")
            .filter_map(|(i, _)| args.get(i + 1).cloned())
            .collect();
        cfg = cfg.with_overrides(&sets)?;
        let maze_gen = gdgr_core::MazeGenSpec::default();
        let maze = gdgr_learn::mazes::maze_list(&map, &maze_gen)?.remove(0);
        let mut env = EnvConfig::default();
        if let Some(g) = arg(&args, "--goal") {
            let goals = gdgr_core::parse_goals(&g, &maze)?;
            env.goal = GoalMode::Fixed(goals[0].0);
        }
        let mut t = Trainer::new(cfg, maze, env, seed)?.with_command(command.clone());
        if let Some(list) = arg(&args, "--train-mazes") {
            t = t.with_training_mazes(gdgr_learn::mazes::maze_list(&list, &maze_gen)?)?;
        }
        if let Some(dir) = &run_dir {
            t = t.with_run_dir(dir)?;
        }
        t
    };
    eprintln!("config: {:?}", trainer.cfg);
    let t0 = Instant::now();
    let schedule = Schedule::inline(Some(updates), (target > 0.0).then_some(target));
    train(
        &mut trainer,
        &mut InlineEnvs,
        &schedule,
        &mut |p| match p.event {
            Event::Tick if p.updates % 1000 == 0 => eprintln!(
                "u {:>7} env {:>8} ep {:>6} {:>6.1} u/s wall {:>7.1}s train_succ {:.2} alpha {:.4} ent {:.2} qloss {:.4} q {:.2}",
                p.updates,
                p.env_steps,
                p.episodes,
                p.updates_per_sec,
                p.wall_secs,
                p.train_success_rate,
                p.stats.alpha,
                p.stats.entropy,
                p.stats.critic_loss,
                p.stats.mean_q
            ),
            Event::Evaluated => {
                let e = p.eval.unwrap();
                eprintln!(
                    "EVAL u {} env {} wall {:.1}s success {:.3} return {:.1} steps {:.1} to_goal {:?}",
                    p.updates,
                    p.env_steps,
                    p.wall_secs,
                    e.success_rate,
                    e.mean_return,
                    e.mean_steps,
                    e.mean_steps_to_goal
                );
            }
            Event::Checkpointed => eprintln!("checkpoint at {} updates", p.updates),
            _ => {}
        },
    )?;
    eprintln!(
        "done: {} updates, wall {:.1}s (this process {:.1}s)",
        trainer.updates(),
        trainer.wall_secs(),
        t0.elapsed().as_secs_f64()
    );
    if let Some(dir) = export {
        // Confirm on the 200-pair evaluation before exporting.
        let e = trainer.evaluate_with(200, trainer.cfg.eval_seed)?;
        eprintln!("export evaluation (200 pairs): {e:?}");
        if target == 0.0 || e.success_rate >= target {
            trainer.export_policy(&dir, Some(e))?;
            eprintln!("exported policy to {dir}");
        } else {
            eprintln!(
                "not exported: success {} below target {target}",
                e.success_rate
            );
        }
    }
    Ok(())
}
