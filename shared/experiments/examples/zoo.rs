//! Quick zoo evaluation for development: `cargo run --release -p gdgr-experiments --example zoo --
//! <map/style>... [--max N] [--set key=value]...` prints the state+action table.
//! Settings keys: scorer, clamp, stagger, kappas (comma list), step, heps, hweight, scales, aeps, none,
//! actions, pen, eta, r, sigma, temper (temperature,floor: one calibration map). `ZOO_DIR` (default tests/data/zoo) and `AGENT_POLICY` (the policy
//! behind `sac-*` styles, default policies/zoo_sac_seed7) pick other sets.

use std::path::PathBuf;

use gdgr_experiments::zoo_eval::{self, EvalSpec, Format};
use gdgr_learn::{Policy, PolicyGoalModel};
use gdgr_recognize::{RecognizerConfig, Scorer};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut sets = Vec::new();
    let mut max = None;
    let mut cfg = RecognizerConfig::for_observed_agents();
    let mut formats = vec![Format::StateAction];
    let mut summary = false;

    let mut i = 0;
    while i < args.len() {
        match args[i].as_str() {
            "--max" => {
                max = Some(args[i + 1].parse()?);
                i += 1;
            }
            "--all-formats" => formats = Format::ALL.to_vec(),
            "--summary" => summary = true,
            "--set" => {
                let (k, v) = args[i + 1].split_once('=').expect("key=value");
                let list =
                    |v: &str| -> Vec<f64> { v.split(',').map(|x| x.parse().unwrap()).collect() };
                match k {
                    "scorer" => cfg.scorer = v.parse::<Scorer>()?,
                    "clamp" => cfg.clamp = v.parse()?,
                    "kappas" => cfg.marginal.heading_kappas = list(v),
                    "step" => cfg.marginal.heading_step = v.parse()?,
                    "routes" => {
                        cfg.marginal.routes = v
                            .split(',')
                            .map(|r| match r {
                                "any" => gdgr_recognize::marginal::Route::AnyAngle,
                                "grid4" => gdgr_recognize::marginal::Route::Grid4,
                                _ => panic!("route any|grid4"),
                            })
                            .collect()
                    }
                    "rho" => cfg.marginal.subgoal_prior = v.parse()?,
                    "sw" => cfg.marginal.subgoal_switch = v.parse()?,
                    "asub" => cfg.marginal.action_subgoals = v.parse()?,
                    "clear" => cfg.marginal.heading_clearance = v.parse()?,
                    "heps" => cfg.marginal.heading_eps = v.parse()?,
                    "hweight" => cfg.marginal.heading_weight = v.parse()?,
                    "scales" => {
                        cfg.marginal.action_scales = list(v).into_iter().map(|x| x as f32).collect()
                    }
                    "aspace" => cfg.marginal.action_spacing = v.parse()?,
                    "stagger" => cfg.marginal.stagger_actions = v.parse()?,
                    "aweight" => cfg.marginal.action_weight = v.parse()?,
                    "aeps" => cfg.marginal.action_eps = v.parse()?,
                    "none" => cfg.marginal.none_prior = v.parse()?,
                    "actions" => cfg.marginal.actions = v.parse()?,
                    "pen" => cfg.passed_goal_penalty = v.parse()?,
                    "eta" => cfg.marginal.end_arrival_prior = v.parse()?,
                    "r" => cfg.marginal.end_radius = v.parse()?,
                    "sigma" => cfg.marginal.end_sigma = v.parse()?,
                    // One calibration map for every trace: temperature, then floor.
                    // The prior's own mixture of maps (what a fresh agent would get).
                    "temper" if v == "prior" => {
                        cfg.tempering = gdgr_recognize::calibration::Tempering::learned(
                            &[0.0; gdgr_recognize::calibration::CALIBRATION_MAPS],
                        );
                    }
                    "temper" => {
                        let tf = list(v);
                        cfg.tempering = Some(gdgr_recognize::calibration::Tempering {
                            temperatures: vec![tf[0]],
                            floors: vec![tf[1]],
                            weights: vec![1.0],
                        });
                    }
                    _ => anyhow::bail!("unknown key {k}"),
                }
                i += 1;
            }
            s => {
                let (m, st) = s.split_once('/').expect("map/style");
                sets.push((m.to_string(), st.to_string()));
            }
        }
        i += 1;
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let (policy, meta) = Policy::load(root.join("policies/four_rooms"))?;
    let maze = gdgr_core::Maze::builtin("four_rooms")?;
    let gc = PolicyGoalModel::new(policy, &meta, maze.clone());

    let agent_dir = std::env::var("AGENT_POLICY")
        .map(PathBuf::from)
        .unwrap_or(root.join("policies/zoo_sac_seed7"));
    let agent = Policy::load(agent_dir)
        .ok()
        .map(|(p, m)| PolicyGoalModel::new(p, &m, maze.clone()));
    let spec = EvalSpec {
        dir: std::env::var("ZOO_DIR")
            .map(PathBuf::from)
            .unwrap_or(root.join("tests/data/zoo")),
        sets,
        config: cfg,
        policy: Some(("four_rooms", &gc)),
        agent_policy: agent.as_ref().map(|a| a as &dyn gdgr_recognize::GoalModel),
        formats: formats.clone(),
        max_traces: max,
        seed: 1,
    };
    let t = std::time::Instant::now();
    let rows = zoo_eval::run(&spec, |_, _| {})?;
    if summary {
        // Per style: mean accuracy, mean gap to the ceiling, mean / max ECE, mean log-loss,
        // levels whose log-loss is above uniform.
        let mut styles: Vec<String> = rows.iter().map(|r| r.style.clone()).collect();
        styles.sort();
        styles.dedup();
        let mut line = String::new();
        for st in styles {
            let sel: Vec<_> = rows
                .iter()
                .filter(|r| r.style == st && !r.is_pooled())
                .collect();
            let pooled: Vec<String> = rows
                .iter()
                .filter(|r| r.style == st && r.is_pooled())
                .map(|r| {
                    format!(
                        "{:?} ece {:.3} ll {:.3}",
                        r.mode, r.calibration.ece, r.calibration.log_loss
                    )
                })
                .collect();
            let n = sel.len() as f64;
            let acc = sel.iter().map(|r| r.accuracy).sum::<f64>() / n;
            let ece = sel.iter().map(|r| r.calibration.ece).sum::<f64>() / n;
            let emax = sel.iter().map(|r| r.calibration.ece).fold(0.0, f64::max);
            let ll = sel.iter().map(|r| r.calibration.log_loss).sum::<f64>() / n;
            let over = sel
                .iter()
                .filter(|r| r.calibration.log_loss > r.calibration.uniform_log_loss)
                .count();
            let gaps: Vec<f64> = sel.iter().filter_map(|r| r.gap()).collect();
            let gap = if gaps.is_empty() {
                f64::NAN
            } else {
                gaps.iter().sum::<f64>() / gaps.len() as f64
            };
            line.push_str(&format!(
                " | {st}: acc {acc:.3} gap {gap:.3} ece {ece:.3}/{emax:.3} ll {ll:.3} over {over} pooled {}",
                pooled.join(", ")
            ));
        }
        println!("{}{line}", args.join(" "));
    } else {
        for f in formats {
            println!("{}", zoo_eval::markdown(&rows, f));
        }
    }
    eprintln!("{:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}
