//! `gdgr eval`: the evaluation report. [`run`] evaluates the recognizer on the zoo's observed
//! agents (styles we tuned on and styles held out, [`crate::zoo_eval`]): accuracy beside the
//! true-model ceiling, log-loss, Brier and ECE per level and mode, reliability diagrams, and the
//! learning curve of the observer model on every held-out style; with `--synthetic` the older
//! suite on traces simulated on the fly ([`crate::policy_eval`]). It writes the report's files
//! (CSV, markdown, SVG) into the output folder and prints the markdown.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use gdgr_core::Maze;
use gdgr_learn::SHIPPED_POLICY_DIR;
use gdgr_service::exit::input;

use crate::policy_eval::{self as eval, Agent, EvalConfig, EvalRow, LEVELS, TaskSet};
use crate::table::Table;
use crate::view::Mode;
use gdgr_learn::Policy;

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The small size for tests and CI: 10 traces per zoo set and a short learning curve
    /// (synthetic suite: 1 trace per gr_libs (task, goal), 8 random goal sets, per agent).
    #[arg(long)]
    pub quick: bool,
    /// The zoo: every `<map>/<style>.csv|json` set under this folder is evaluated.
    #[arg(long, default_value = "tests/data/zoo")]
    pub zoo: PathBuf,
    /// The policy that generated the `sac-seed7` style (its true-model ceiling).
    #[arg(long, default_value = "policies/zoo_sac_seed7")]
    pub agent_policy: PathBuf,
    /// Run the older synthetic suite instead (expert and GC-policy traces simulated on the fly,
    /// the `loglik` recognizer).
    #[arg(long)]
    pub synthetic: bool,
    /// Recognition per domain instead: every domain of the store `--state` with a GC policy
    /// (e.g. after `gdgr run --tasks config/tasks/mixed.toml`), each recognized with its own
    /// policy on its own expert and GC-policy traces (`--traces` per agent, goal sets drawn the
    /// same way relative to each maze), beside the `--policy` four_rooms figures, each shortfall
    /// with its 95% interval and split into the maze's share and the recognizer's;
    /// domains.csv and domains.md. The store must not be open elsewhere (stop its deployment).
    #[arg(long)]
    pub domains: bool,
    /// Traces per agent and domain of `--domains` (default 800: a shortfall's 95% interval is
    /// about +-0.05; 8 with `--quick`).
    #[arg(long, value_name = "N")]
    pub traces: Option<usize>,
    /// The recognizer settings `--domains` scores with: `deployed` (the live recognizer's, for
    /// agents that are not ours) or `learned-policy` (the GC policy's clamped action likelihood).
    #[arg(long, value_enum, default_value_t = crate::domain_eval::DomainRecognizer::Deployed)]
    pub recognizer: crate::domain_eval::DomainRecognizer,
    /// The store of `--domains` (default: $GDGR_STATE, else ./gdgr-state).
    #[arg(long, value_name = "DIR")]
    pub state: Option<PathBuf>,
    /// Seed of every trace, start and observed subset.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The GC policy evaluated (and the GC agent).
    #[arg(long, default_value = SHIPPED_POLICY_DIR)]
    pub policy: PathBuf,
    /// Override the recognizer's robust clamp (nats per observation), for ablations.
    #[arg(long)]
    pub clamp: Option<f64>,
    /// Override the penalty, in nats, for a goal the agent reached and went on from (0: off),
    /// for ablations; the ceiling keeps the default (the agents here stop at their goal).
    #[arg(long, value_name = "NATS")]
    pub passed_goal_penalty: Option<f64>,
    /// Output folder: zoo.csv, zoo.md, reliability_<map>_<style>.svg, learning.csv,
    /// learning_<style>.svg (every held-out style on the policy's map)
    /// (synthetic: eval.csv, eval.md, eval_prefix.svg, eval_subset.svg).
    #[arg(long, default_value = "runs/eval")]
    pub out: PathBuf,
}

fn plot(rows: &[EvalRow], mode: Mode, path: &std::path::Path) -> anyhow::Result<()> {
    let mut names = Vec::new();
    let mut points = Vec::new();
    let mut agents: Vec<Agent> = rows.iter().map(|r| r.agent).collect();
    agents.dedup();
    for agent in &agents {
        for ceiling in [false, true] {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.tasks == TaskSet::All && r.mode == mode && &r.agent == agent)
                .map(|r| {
                    let m = if ceiling { &r.ceiling } else { &r.ours };
                    (r.observability, m.accuracy)
                })
                .collect();
            names.push(format!(
                "{agent} {}",
                if ceiling { "ceiling" } else { "ours" }
            ));
            points.push(pts);
        }
    }
    let series: Vec<gdgr_plot::Series> = names
        .iter()
        .zip(&points)
        .map(|(n, p)| gdgr_plot::Series { name: n, points: p })
        .collect();
    gdgr_plot::line_chart_svg(
        path,
        &format!("Goal recognition accuracy, {mode} observability (four_rooms)"),
        "observability",
        "accuracy",
        &series,
        Some((0.0, 1.0)),
    )?;
    Ok(())
}

/// Runs the evaluation `a` asks for and writes its report.
pub fn run(a: &EvalArgs) -> anyhow::Result<()> {
    if a.domains {
        domains(a)
    } else if a.synthetic {
        synthetic(a)
    } else {
        zoo(a)
    }
}

fn domains(a: &EvalArgs) -> anyhow::Result<()> {
    use crate::domain_eval::{self, DomainPolicy};
    let reference = DomainPolicy::load(&a.policy).map_err(input)?;
    let reference_hash = reference.domain;
    let state = gdgr_store::state_dir(a.state.as_deref());
    let mut list = vec![reference];
    for d in domain_eval::from_store(&state)? {
        if d.domain != reference_hash {
            list.push(d);
        }
    }
    let mut cfg = if a.quick {
        domain_eval::DomainEvalConfig::quick(a.seed)
    } else {
        domain_eval::DomainEvalConfig::full(a.seed)
    };
    if let Some(n) = a.traces {
        cfg.traces = n;
    }
    cfg.recognizer = a.recognizer.config();
    if let Some(c) = a.clamp {
        cfg.recognizer.clamp = c;
    }
    cfg.recognizer
        .validate(1)
        .map_err(|e| input(format!("--clamp: {e}")))?;
    let per_domain = (cfg.traces * EvalConfig::agents().len()) as u64;
    let bar = indicatif::ProgressBar::new(per_domain * list.len() as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} eval {msg} [{bar:30}] {pos}/{len} traces, {elapsed} (eta {eta})",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let t = std::time::Instant::now();
    let mut base = 0u64;
    let mut last_map = String::new();
    let rows = domain_eval::run(&cfg, &list, reference_hash, |map, k| {
        if map != last_map {
            if !last_map.is_empty() {
                base += per_domain;
            }
            last_map = map.to_string();
            bar.set_message(map.to_string());
        }
        bar.set_position(base + k as u64);
    })?;
    bar.finish_and_clear();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let csv = a.out.join("domains.csv");
    std::fs::write(&csv, domain_eval::csv(&rows))
        .with_context(|| format!("writing {}", csv.display()))?;
    let md = format!(
        "# gdgr eval --domains ({}, seed {}, {} domains, {per_domain} traces each ({} per agent), recognizer {} (scorer {:?}, clamp {}), {:.0} s)\n\nLevels {:?}; each domain recognized with its own GC policy on random goal sets of its own map: 3-5 goals, the start and every goal pairwise at least a quarter of the maze's path diameter apart (`domain_eval::DOMAIN_GOAL_SETS`).\n\n{}",
        if a.quick { "--quick" } else { "full" },
        a.seed,
        list.len(),
        cfg.traces,
        a.recognizer.name(),
        cfg.recognizer.scorer,
        cfg.recognizer.clamp,
        t.elapsed().as_secs_f64(),
        LEVELS,
        domain_eval::markdown(&rows)
    );
    let mdp = a.out.join("domains.md");
    std::fs::write(&mdp, &md).with_context(|| format!("writing {}", mdp.display()))?;
    println!("{md}");
    Ok(())
}

fn zoo(a: &EvalArgs) -> anyhow::Result<()> {
    use crate::zoo_eval::{self, EvalSpec, Format, LearnSpec};
    let (policy, meta) = Policy::load(&a.policy)
        .map_err(|e| input(format!("loading the policy in {}: {e}", a.policy.display())))?;
    let maze = Maze::parse(&meta.map, &meta.maze_ascii).map_err(input)?;
    let gc = gdgr_learn::PolicyGoalModel::new(policy, &meta, maze.clone());
    let agent = match Policy::load(&a.agent_policy) {
        Ok((p, m)) => Some(gdgr_learn::PolicyGoalModel::new(p, &m, maze.clone())),
        Err(e) => {
            tracing::warn!(policy = %a.agent_policy.display(), error = %e, "no agent policy: the sac-seed7 ceiling is not computed");
            None
        }
    };
    let mut sets = Vec::new();
    for map in gdgr_zoo::list_maps(&a.zoo).map_err(input)? {
        for style in gdgr_zoo::list_styles(&a.zoo, &map).map_err(input)? {
            sets.push((map.clone(), style));
        }
    }
    if sets.is_empty() {
        return Err(input(format!("no zoo set under {}", a.zoo.display())));
    }
    let mut config = gdgr_recognize::RecognizerConfig::for_observed_agents();
    if let Some(p) = a.passed_goal_penalty {
        config.passed_goal_penalty = p;
        config
            .validate(1)
            .map_err(|e| input(format!("--passed-goal-penalty: {e}")))?;
    }
    let spec = EvalSpec {
        dir: a.zoo.clone(),
        sets: sets.clone(),
        config: config.clone(),
        policy: Some((meta.map.as_str(), &gc)),
        agent_policy: agent.as_ref().map(|m| m as &dyn gdgr_recognize::GoalModel),
        formats: Format::ALL.to_vec(),
        max_traces: a.quick.then_some(10),
        seed: a.seed,
    };
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} eval [{bar:30}] {pos}/{len} traces, {elapsed} (eta {eta})",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let t = std::time::Instant::now();
    let rows = zoo_eval::run(&spec, |k, n| {
        bar.set_length(n as u64);
        bar.set_position(k as u64)
    })?;
    bar.finish_and_clear();
    let eval_s = t.elapsed().as_secs_f64();
    // The learning curve of every held-out style on the policy's map.
    let (n_learn, n_test, cps) = if a.quick {
        (10, 10, vec![0, 10])
    } else {
        (30, 30, vec![0, 5, 10, 20, 30])
    };
    let mut curves = Vec::new();
    for style in zoo_eval::HELD_OUT {
        if !sets.iter().any(|(m, s)| m == &meta.map && s == style) {
            continue;
        }
        let c = zoo_eval::learning_curve(&LearnSpec {
            dir: a.zoo.clone(),
            map: meta.map.clone(),
            style: style.into(),
            n_learn,
            n_test,
            checkpoints: cps.clone(),
            // Prefixes, and the full trace (with its end evidence).
            levels: vec![0.3, 0.5, 0.7, 1.0],
            config: config.clone(),
            policy: Some(&gc),
            seed: a.seed,
        })?;
        curves.push((style, c));
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let csv = a.out.join("zoo.csv");
    std::fs::write(&csv, zoo_eval::csv(&rows))
        .with_context(|| format!("writing {}", csv.display()))?;
    let mut md = format!(
        "# gdgr eval: the zoo ({}, seed {}, {} sets, {:.0} s)\n\nOurs = `RecognizerConfig::for_observed_agents()` (scorer `marginal`) with the GC policy `{}` as action model on {} (elsewhere heading and end evidence only). Ceiling = exact Bayes with the style's true generative model (n/a where it is not known). Held-out styles, not used for tuning (exceptions disclosed in `shared/recognize/MEASUREMENTS.md`: detour after `subgoal_prior`, one rejected variant of the intermediate targets; the errand tuning style shares the detour agent's idea, a drive somewhere else first, with another planner, controller and choice of cell): {:?}.\n\n",
        if a.quick { "--quick" } else { "full" },
        a.seed,
        sets.len(),
        eval_s,
        a.policy.display(),
        meta.map,
        zoo_eval::HELD_OUT
    );
    for f in Format::ALL {
        md.push_str(&zoo_eval::markdown(&rows, f));
        md.push('\n');
    }
    let mut learn_csv = Table::new([
        "style",
        "learned_traces",
        "demonstrations",
        "observability",
        "n",
        "accuracy",
        "log_loss",
        "ece",
        "temperature",
        "floor",
    ]);
    for (style, c) in &curves {
        md.push_str(&format!(
            "## Learning the observed agent ({} / {style}, held out)\n\nAccuracy and log-loss of the true goal at prefixes and on the full trace (obs 1) of {} further traces after learning from the first k traces of a shuffled sequence (`--learn` semantics: a trace that ended within 0.6 m of a candidate is a demonstration of it). Observer weight: the fitted model's prior weight in the action stream; detour prior: the agent's learned `subgoal_prior`; gates: whether the fitted observer model and the learned heading prior are used (each only while it has predicted this agent's goals better than without it); temperature, floor: the means of the agent's learned calibration map (a temperature below 1 flattens the posterior, above 1 sharpens it; a floor is the probability put on the goals uniformly; none before {} demonstrations).\n\n",
            meta.map,
            c.first().map_or(0, |p| p.n),
            gdgr_recognize::observer::TEMPER_MIN_DEMOS
        ));
        let mut table = Table::new([
            "learned traces",
            "demonstrations",
            "observer weight",
            "detour prior",
            "gates (observer, heading)",
            "temperature",
            "floor",
            "obs",
            "accuracy",
            "log-loss",
            "ECE",
        ]);
        let open = |b: bool| if b { "on" } else { "off" };
        let or_dash = |v: Option<f64>, d: usize| v.map_or("-".into(), |w| format!("{w:.d$}"));
        for p in c {
            table.push(vec![
                p.learned_traces.to_string(),
                p.demonstrations.to_string(),
                or_dash(p.observer_weight, 2),
                or_dash(p.detour_prior, 2),
                format!("{}, {}", open(p.observer_open), open(p.heading_open)),
                or_dash(p.temperature, 2),
                or_dash(p.floor, 3),
                p.level.to_string(),
                format!("{:.3}", p.accuracy),
                format!("{:.3}", p.log_loss),
                format!("{:.3}", p.ece),
            ]);
            learn_csv.push(vec![
                style.to_string(),
                p.learned_traces.to_string(),
                p.demonstrations.to_string(),
                p.level.to_string(),
                p.n.to_string(),
                format!("{:.4}", p.accuracy),
                format!("{:.4}", p.log_loss),
                format!("{:.4}", p.ece),
                p.temperature.map_or(String::new(), |t| format!("{t:.4}")),
                p.floor.map_or(String::new(), |t| format!("{t:.4}")),
            ]);
        }
        md.push_str(&table.markdown());
        md.push('\n');
        let mut names = Vec::new();
        let mut pts = Vec::new();
        for level in [0.3, 0.5, 0.7, 1.0] {
            names.push(if level == 1.0 {
                "full trace".to_string()
            } else {
                format!("prefix {level}")
            });
            pts.push(
                c.iter()
                    .filter(|p| p.level == level)
                    .map(|p| (p.learned_traces as f64, p.accuracy))
                    .collect::<Vec<_>>(),
            );
        }
        let series: Vec<gdgr_plot::Series> = names
            .iter()
            .zip(&pts)
            .map(|(n, p)| gdgr_plot::Series { name: n, points: p })
            .collect();
        gdgr_plot::line_chart_svg(
            &a.out.join(format!("learning_{style}.svg")),
            &format!("Recognition of a recurring agent ({style}, held out) by task index"),
            "traces learned from",
            "accuracy on held-out traces",
            &series,
            Some((0.0, 1.0)),
        )?;
    }
    if !curves.is_empty() {
        let path = a.out.join("learning.csv");
        std::fs::write(&path, learn_csv.csv())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let mdp = a.out.join("zoo.md");
    std::fs::write(&mdp, &md).with_context(|| format!("writing {}", mdp.display()))?;
    let svgs = zoo_eval::reliability_svgs(&rows, &a.out)?;
    print!("{md}");
    println!(
        "\nwrote {}, {}, {} reliability diagrams{} in {}",
        csv.display(),
        mdp.display(),
        svgs.len(),
        if curves.is_empty() {
            String::new()
        } else {
            format!(", learning.csv, {} learning_<style>.svg", curves.len())
        },
        a.out.display()
    );
    Ok(())
}

fn synthetic(a: &EvalArgs) -> anyhow::Result<()> {
    let (policy, meta) = Policy::load(&a.policy)
        .map_err(|e| input(format!("loading the policy in {}: {e}", a.policy.display())))?;
    let maze = Maze::parse(&meta.map, &meta.maze_ascii).map_err(input)?;
    let cfg = if a.quick {
        EvalConfig::quick(a.seed)
    } else {
        EvalConfig::full(a.seed)
    };
    let mut cfg = cfg;
    if let Some(c) = a.clamp {
        cfg.recognizer.clamp = c;
        cfg.recognizer
            .validate(1)
            .map_err(|e| input(format!("--clamp: {e}")))?;
    }
    if let Some(p) = a.passed_goal_penalty {
        cfg.recognizer.passed_goal_penalty = p;
        cfg.recognizer
            .validate(1)
            .map_err(|e| input(format!("--passed-goal-penalty: {e}")))?;
    }
    let n = cfg.n_traces();
    let bar = indicatif::ProgressBar::new(n as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} eval [{bar:30}] {pos}/{len} traces, {elapsed} (eta {eta})",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let t = std::time::Instant::now();
    let rows = eval::run(&cfg, &policy, &meta, &maze, |k| bar.set_position(k as u64))?;
    bar.finish_and_clear();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let csv = a.out.join("eval.csv");
    std::fs::write(&csv, eval::csv(&rows)).with_context(|| format!("writing {}", csv.display()))?;
    let md = eval::markdown(&rows);
    let head = format!(
        "# gdgr eval ({}, seed {}, {n} traces, {:.0} s)\n\nLevels {:?}; ours = the GC policy `{}` with the recognizer's settings (clamp {}, passed-goal penalty {}, arrival margin {} at the end of a trace the view saw end); ceiling = the agent's true generative model, exact Bayes on actions.\n\n",
        if a.quick { "--quick" } else { "full" },
        a.seed,
        t.elapsed().as_secs_f64(),
        LEVELS,
        a.policy.display(),
        cfg.recognizer.clamp,
        cfg.recognizer.passed_goal_penalty,
        cfg.recognizer.arrival_margin
    );
    let mdp = a.out.join("eval.md");
    std::fs::write(&mdp, format!("{head}{md}"))
        .with_context(|| format!("writing {}", mdp.display()))?;
    for mode in Mode::ALL {
        plot(&rows, mode, &a.out.join(format!("eval_{mode}.svg")))?;
    }
    print!("{head}{md}");
    println!(
        "\nwrote {}, {}, eval_prefix.svg and eval_subset.svg in {}",
        csv.display(),
        mdp.display(),
        a.out.display()
    );
    Ok(())
}
