//! Measurements behind the recognizer's defaults and the accuracy tables.
//!
//! `cargo run --release -p gdgr-experiments --example measure -- [SECTION...] [--seeds N] [--map M]`
//! Sections: `traces`, `beta`, `value`, `combine`, `scorers`, `odd`, `table`, `mismatch` (all by
//! default). Observed agents: the expert with noise 0.1 from the gr_libs start cell (1,1) plus
//! U(-0.25, 0.25) start noise ("matched"), the same heading for a goal jittered by
//! U(-0.25, 0.25) ("jitter"), and an expert with other gains and noise 0.3 ("other": kp 2.5,
//! kd 1.5, cruise 2.0 m/s, clearance 0.15) scored by the default-gain model.

use std::collections::HashMap;

use gdgr_core::{Goal, Maze};
use gdgr_recognize::*;
use gdgr_sim::expert::ExpertParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Clone, Copy)]
struct Variant {
    name: &'static str,
    params: ExpertParams,
    goal_jitter: f32,
}

fn variants() -> Vec<Variant> {
    let base = ExpertParams {
        noise_std: 0.1,
        ..Default::default()
    };
    vec![
        Variant {
            name: "matched",
            params: base,
            goal_jitter: 0.0,
        },
        Variant {
            name: "jitter",
            params: base,
            goal_jitter: 0.25,
        },
        Variant {
            name: "other",
            params: ExpertParams {
                kp: 2.5,
                kd: 1.5,
                cruise_speed: 2.0,
                clearance: 0.15,
                noise_std: 0.3,
            },
            goal_jitter: 0.25,
        },
    ]
}

/// Model outputs cached per (state, action) so that sweeps over settings are cheap; misses go to
/// the real model.
struct Cached<'a> {
    inner: &'a ExpertModel,
    ll: HashMap<([u32; 4], [u32; 2]), Vec<f32>>,
    v: HashMap<[u32; 4], Vec<f32>>,
    m: HashMap<[u32; 4], Vec<[f32; 2]>>,
}

fn bits4(s: [f32; 4]) -> [u32; 4] {
    s.map(f32::to_bits)
}

impl<'a> Cached<'a> {
    fn new(inner: &'a ExpertModel, goals: &[[f32; 2]], obs: &[Observation]) -> Self {
        let n = goals.len();
        let mut c = Self {
            inner,
            ll: HashMap::new(),
            v: HashMap::new(),
            m: HashMap::new(),
        };
        for o in obs {
            let mut v = vec![0.0; n];
            inner.value(o.state, goals, &mut v).unwrap();
            c.v.insert(bits4(o.state), v);
            let mut m = vec![[0.0; 2]; n];
            inner.mean_action(o.state, goals, &mut m).unwrap();
            c.m.insert(bits4(o.state), m);
            if let Some(a) = o.action {
                let mut l = vec![0.0; n];
                inner
                    .action_log_likelihood(o.state, a, goals, &mut l)
                    .unwrap();
                c.ll.insert((bits4(o.state), a.map(f32::to_bits)), l);
            }
        }
        c
    }
}

impl GoalModel for Cached<'_> {
    fn action_log_likelihood(
        &self,
        obs: [f32; 4],
        action: [f32; 2],
        goals: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        match self.ll.get(&(bits4(obs), action.map(f32::to_bits))) {
            Some(l) => {
                out.copy_from_slice(l);
                Ok(())
            }
            None => self.inner.action_log_likelihood(obs, action, goals, out),
        }
    }
    fn value(&self, obs: [f32; 4], goals: &[[f32; 2]], out: &mut [f32]) -> Result<(), ModelError> {
        match self.v.get(&bits4(obs)) {
            Some(v) => {
                out.copy_from_slice(v);
                Ok(())
            }
            None => self.inner.value(obs, goals, out),
        }
    }
    fn mean_action(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        match self.m.get(&bits4(obs)) {
            Some(m) => {
                out.copy_from_slice(m);
                Ok(())
            }
            None => self.inner.mean_action(obs, goals, out),
        }
    }
    fn action_spread(
        &self,
        obs: [f32; 4],
        goals: &[[f32; 2]],
        out: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        self.inner.action_spread(obs, goals, out)
    }
    fn maze(&self) -> Option<&Maze> {
        self.inner.maze()
    }
}

struct Case {
    task: usize,
    truth: usize,
    seed: u64,
    trace: Trace,
}

struct Task {
    name: String,
    goals: Vec<Goal>,
    goals_raw: Vec<[f32; 2]>,
    model: ExpertModel,
}

fn build_tasks(maze: &Maze) -> Vec<Task> {
    gr_libs_tasks(maze.name())
        .unwrap()
        .into_iter()
        .map(|t| {
            let goals = t.goal_points(maze);
            let model = ExpertModel::new(maze, &goals, ExpertModelConfig::default()).unwrap();
            Task {
                name: t.name.clone(),
                goals_raw: goals.iter().map(|g| g.0).collect(),
                goals,
                model,
            }
        })
        .collect()
}

fn build_cases(maze: &Maze, tasks: &[Task], v: Variant, seeds: u64) -> Vec<Case> {
    let start = maze.cell_center(gdgr_recognize::grlibs::GR_LIBS_START);
    let mut out = Vec::new();
    for (ti, t) in tasks.iter().enumerate() {
        for (gi, g) in t.goals.iter().enumerate() {
            for seed in 0..seeds {
                let mut rng = ChaCha8Rng::seed_from_u64(1000 * ti as u64 + 100 * gi as u64 + seed);
                let s = [
                    start[0] + rng.random_range(-0.25..=0.25),
                    start[1] + rng.random_range(-0.25..=0.25),
                ];
                let j = v.goal_jitter;
                let goal = if j > 0.0 {
                    [
                        g.0[0] + rng.random_range(-j..=j),
                        g.0[1] + rng.random_range(-j..=j),
                    ]
                } else {
                    g.0
                };
                let trace = expert_trace_with(maze, s, goal, v.params, seed, 1000).unwrap();
                out.push(Case {
                    task: ti,
                    truth: gi,
                    seed,
                    trace,
                });
            }
        }
    }
    out
}

#[derive(Clone, Copy, PartialEq)]
enum Obs {
    Prefix,
    Subset,
}

#[derive(Default, Clone, Copy)]
struct Score {
    n: usize,
    correct: usize,
    nll: f64,
    brier: f64,
    rank: f64,
    stable: f64,
}

impl Score {
    fn add(&mut self, r: &RecognitionResult, truth: usize) {
        self.n += 1;
        self.correct += (r.argmax == truth) as usize;
        self.nll += -r.posterior[truth].max(1e-6).ln();
        self.brier += r
            .posterior
            .iter()
            .enumerate()
            .map(|(i, p)| (p - (i == truth) as u8 as f64).powi(2))
            .sum::<f64>();
        self.rank += r.truth_rank.unwrap() as f64;
        self.stable += r.stable_from.map_or(1.0, |s| s.fraction);
    }
    fn merge(&mut self, o: &Score) {
        self.n += o.n;
        self.correct += o.correct;
        self.nll += o.nll;
        self.brier += o.brier;
        self.rank += o.rank;
        self.stable += o.stable;
    }
    fn acc(&self) -> f64 {
        self.correct as f64 / self.n.max(1) as f64
    }
    fn nll(&self) -> f64 {
        self.nll / self.n.max(1) as f64
    }
    fn brier(&self) -> f64 {
        self.brier / self.n.max(1) as f64
    }
}

struct Prepared<'a> {
    case: &'a Case,
    task: &'a Task,
    full: Vec<Observation>,
    cached: Cached<'a>,
}

fn prepare<'a>(cases: &'a [Case], tasks: &'a [Task]) -> Vec<Prepared<'a>> {
    cases
        .iter()
        .map(|c| {
            let t = &tasks[c.task];
            let full = c.trace.observations();
            let cached = Cached::new(&t.model, &t.goals_raw, &full);
            Prepared {
                case: c,
                task: t,
                full,
                cached,
            }
        })
        .collect()
}

fn observe_set(p: &Prepared, kind: Obs, frac: f64, actions: bool) -> Vec<Observation> {
    let base: Vec<Observation> = if actions {
        p.full.clone()
    } else {
        p.full.iter().map(|o| o.without_action()).collect()
    };
    match kind {
        Obs::Prefix => prefix(&base, frac).unwrap(),
        Obs::Subset => {
            let mut rng = ChaCha8Rng::seed_from_u64(
                p.case.seed * 7919
                    + (frac * 1000.0) as u64
                    + 17 * p.case.task as u64
                    + p.case.truth as u64,
            );
            sorted_random_subset(&base, frac, &mut rng).unwrap()
        }
    }
}

/// Score per task over every prepared case.
fn run(
    prep: &[Prepared],
    cfg: &RecognizerConfig,
    kind: Obs,
    frac: f64,
    actions: bool,
) -> Vec<Score> {
    let mut per_task = vec![Score::default(); 5];
    for p in prep {
        let obs = observe_set(p, kind, frac, actions);
        let r = recognize(&p.cached, &p.task.goals, &obs, cfg, Some(p.case.truth)).unwrap();
        per_task[p.case.task].add(&r, p.case.truth);
    }
    per_task
}

fn total(s: &[Score]) -> Score {
    let mut t = Score::default();
    s.iter().for_each(|x| t.merge(x));
    t
}

const FRACS: [f64; 5] = [0.3, 0.5, 0.7, 0.9, 1.0];

/// Pooled over prefix and subset at every observability.
fn pooled(prep: &[Prepared], cfg: &RecognizerConfig, actions: bool) -> (Score, Score) {
    let (mut pre, mut sub) = (Score::default(), Score::default());
    for f in FRACS {
        pre.merge(&total(&run(prep, cfg, Obs::Prefix, f, actions)));
        sub.merge(&total(&run(prep, cfg, Obs::Subset, f, actions)));
    }
    (pre, sub)
}

fn fmt(s: &Score) -> String {
    format!("{:.3} / {:.2} / {:.3}", s.acc(), s.nll(), s.brier())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut seeds = 4u64;
    let mut map = "four_rooms".to_string();
    let mut sections: Vec<String> = Vec::new();
    let mut i = 0;
    while i < args.len() {
        if args[i] == "--seeds" {
            seeds = args[i + 1].parse().unwrap();
            i += 2;
        } else if args[i] == "--map" {
            map = args[i + 1].clone();
            i += 2;
        } else {
            sections.push(args[i].clone());
            i += 1;
        }
    }
    let all = sections.is_empty();
    let want = |s: &str| all || sections.iter().any(|x| x == s);
    let maze = Maze::builtin(&map).unwrap();
    println!("# map {map}, {seeds} seeds per (task, goal)");
    let tasks = build_tasks(&maze);
    let vs = variants();
    let t0 = std::time::Instant::now();
    let cases: Vec<Vec<Case>> = vs
        .iter()
        .map(|v| build_cases(&maze, &tasks, *v, seeds))
        .collect();
    let preps: Vec<Vec<Prepared>> = cases.iter().map(|c| prepare(c, &tasks)).collect();
    eprintln!(
        "{} traces per variant, prepared in {:.1}s",
        cases[0].len(),
        t0.elapsed().as_secs_f64()
    );
    let d = RecognizerConfig::default();

    if want("traces") {
        println!("\n## Traces (steps; success rate)\n");
        for (v, cs) in vs.iter().zip(&cases) {
            let lens: Vec<usize> = cs.iter().map(|c| c.trace.len()).collect();
            let ok = cs.iter().filter(|c| c.trace.success).count();
            println!(
                "{}: n {} mean len {:.0} min {} max {} success {}/{}",
                v.name,
                cs.len(),
                lens.iter().sum::<usize>() as f64 / lens.len() as f64,
                lens.iter().min().unwrap(),
                lens.iter().max().unwrap(),
                ok,
                cs.len()
            );
        }
    }

    if want("beta") {
        println!(
            "\n## Action evidence: beta x clamp (acc / NLL / Brier, pooled over obs 0.3..1.0, prefix | subset)\n"
        );
        println!("| agent | beta | robust clamp | prefix | subset |\n|---|---|---|---|---|");
        for (v, prep) in vs.iter().zip(&preps) {
            for beta in [0.2, 0.5, 1.0] {
                for clamp in [None, Some(0.5), Some(1.0), Some(2.0), Some(5.0), Some(10.0)] {
                    let cfg = RecognizerConfig {
                        beta,
                        robust: clamp.is_some(),
                        clamp: clamp.unwrap_or(10.0),
                        value_evidence: ValueEvidence::Off,
                        ..d.clone()
                    };
                    let (pre, sub) = pooled(prep, &cfg, true);
                    println!(
                        "| {} | {beta} | {} | {} | {} |",
                        v.name,
                        clamp.map_or("off".into(), |c| c.to_string()),
                        fmt(&pre),
                        fmt(&sub)
                    );
                }
            }
        }
    }

    if want("value") {
        println!(
            "\n## State-only evidence: value_beta x per-step x clamp (acc / NLL / Brier, pooled)\n"
        );
        println!(
            "| agent | value_beta | per step | clamp | prefix | subset |\n|---|---|---|---|---|---|"
        );
        for (v, prep) in vs.iter().zip(&preps) {
            for vb in [0.5, 1.0, 2.0] {
                for per_step in [false, true] {
                    for clamp in [None, Some(0.25), Some(0.5), Some(1.0)] {
                        let cfg = RecognizerConfig {
                            scorer: Scorer::Loglik,
                            value_beta: vb,
                            value_per_step: per_step,
                            robust: clamp.is_some(),
                            clamp: clamp.unwrap_or(10.0),
                            ..d.clone()
                        };
                        let (pre, sub) = pooled(prep, &cfg, false);
                        println!(
                            "| {} | {vb} | {per_step} | {} | {} | {} |",
                            v.name,
                            clamp.map_or("off".into(), |c| c.to_string()),
                            fmt(&pre),
                            fmt(&sub)
                        );
                    }
                }
            }
        }
    }

    if want("combine") {
        println!(
            "\n## Actions and states: when to add value evidence (acc / NLL / Brier, pooled)\n"
        );
        println!(
            "| agent | clamp | value evidence | value_beta | prefix | subset |\n|---|---|---|---|---|---|"
        );
        for (v, prep) in vs.iter().zip(&preps) {
            for clamp in [0.25, 0.5, 1.0, 2.0] {
                for ve in [
                    ValueEvidence::Off,
                    ValueEvidence::Unexplained,
                    ValueEvidence::Always,
                ] {
                    for vb in [0.5, 1.0, 2.0, 3.0] {
                        if ve == ValueEvidence::Off && vb != 1.0 {
                            continue;
                        }
                        let cfg = RecognizerConfig {
                            value_evidence: ve,
                            value_beta: vb,
                            clamp,
                            ..d.clone()
                        };
                        let (pre, sub) = pooled(prep, &cfg, true);
                        println!(
                            "| {} | {clamp} | {ve:?} | {vb} | {} | {} |",
                            v.name,
                            fmt(&pre),
                            fmt(&sub)
                        );
                    }
                }
            }
        }
    }

    if want("infer") {
        println!(
            "\n## States only: inferred actions x value evidence (acc / NLL / Brier, pooled)\n"
        );
        println!(
            "| agent | infer actions | value evidence | prefix | subset |\n|---|---|---|---|---|"
        );
        for (v, prep) in vs.iter().zip(&preps) {
            for infer in [false, true] {
                for ve in [ValueEvidence::Off, ValueEvidence::Always] {
                    if !infer && ve == ValueEvidence::Off {
                        continue;
                    }
                    let cfg = RecognizerConfig {
                        infer_actions: infer,
                        value_evidence: ve,
                        ..d.clone()
                    };
                    let (pre, sub) = pooled(prep, &cfg, false);
                    println!(
                        "| {} | {infer} | {ve:?} | {} | {} |",
                        v.name,
                        fmt(&pre),
                        fmt(&sub)
                    );
                }
            }
        }
    }

    if want("ablate") {
        println!(
            "\n## Ablation with actions: prefix accuracy per observability, then pooled acc / NLL (prefix | subset)\n"
        );
        println!(
            "| agent | robust clamp | value evidence | 0.3 | 0.5 | 0.7 | 0.9 | 1.0 | pooled prefix | pooled subset |\n|---|---|---|---|---|---|---|---|---|---|"
        );
        for (v, prep) in vs.iter().zip(&preps) {
            for clamp in [None, Some(0.5), Some(2.0)] {
                for ve in [
                    ValueEvidence::Off,
                    ValueEvidence::Unexplained,
                    ValueEvidence::Always,
                ] {
                    let cfg = RecognizerConfig {
                        robust: clamp.is_some(),
                        clamp: clamp.unwrap_or(1.0),
                        value_evidence: ve,
                        ..d.clone()
                    };
                    let cells: Vec<String> = FRACS
                        .iter()
                        .map(|f| {
                            format!(
                                "{:.3}",
                                total(&run(prep, &cfg, Obs::Prefix, *f, true)).acc()
                            )
                        })
                        .collect();
                    let (pre, sub) = pooled(prep, &cfg, true);
                    println!(
                        "| {} | {} | {ve:?} | {} | {:.3} / {:.2} | {:.3} / {:.2} |",
                        v.name,
                        clamp.map_or("off".into(), |c| c.to_string()),
                        cells.join(" | "),
                        pre.acc(),
                        pre.nll(),
                        sub.acc(),
                        sub.nll()
                    );
                }
            }
        }
    }

    if want("converge") {
        println!(
            "\n## Full observation: accuracy, mean fraction of the trace before the truth stays on top (1 if never), mean entropy-free NLL\n"
        );
        println!(
            "| agent | scorer | observations | accuracy | stable from (fraction) | NLL |\n|---|---|---|---|---|---|"
        );
        for (v, prep) in vs.iter().zip(&preps) {
            for (sc, actions) in [
                (Scorer::Loglik, true),
                (Scorer::Loglik, false),
                (Scorer::Value, false),
                (Scorer::GrLibsL1, true),
            ] {
                let cfg = RecognizerConfig {
                    scorer: sc,
                    ..d.clone()
                };
                let t = total(&run(prep, &cfg, Obs::Prefix, 1.0, actions));
                if sc == Scorer::Loglik && actions {
                    for (label, c) in [
                        (
                            "exact Bayes (no clamp, no value)",
                            RecognizerConfig {
                                robust: false,
                                value_evidence: ValueEvidence::Off,
                                ..d.clone()
                            },
                        ),
                        (
                            "clamp 0.5, no value",
                            RecognizerConfig {
                                value_evidence: ValueEvidence::Off,
                                ..d.clone()
                            },
                        ),
                        (
                            "no clamp, value always",
                            RecognizerConfig {
                                robust: false,
                                ..d.clone()
                            },
                        ),
                    ] {
                        let t = total(&run(prep, &c, Obs::Prefix, 1.0, true));
                        println!(
                            "| {} | loglik, {label} | actions + states | {:.3} | {:.3} | {:.3} |",
                            v.name,
                            t.acc(),
                            t.stable / t.n as f64,
                            t.nll()
                        );
                    }
                }
                println!(
                    "| {} | {sc} | {} | {:.3} | {:.3} | {} |",
                    v.name,
                    if actions {
                        "actions + states"
                    } else {
                        "states only"
                    },
                    t.acc(),
                    t.stable / t.n as f64,
                    if sc.is_distance() {
                        "-".to_string()
                    } else {
                        format!("{:.3}", t.nll())
                    }
                );
            }
        }
    }

    if want("scorers") {
        println!("\n## Scorers (accuracy, pooled over obs 0.3..1.0; prefix | subset)\n");
        println!("| agent | scorer | prefix | subset |\n|---|---|---|---|");
        for (v, prep) in vs.iter().zip(&preps) {
            for sc in Scorer::ALL {
                let cfg = RecognizerConfig {
                    scorer: sc,
                    ..d.clone()
                };
                let (pre, sub) = pooled(prep, &cfg, true);
                println!(
                    "| {} | {sc} | {:.3} | {:.3} |",
                    v.name,
                    pre.acc(),
                    sub.acc()
                );
            }
        }
    }

    if want("odd") {
        println!("\n## One flipped action (a -> -a) at the middle step of the observed part\n");
        println!(
            "| agent | setting | observed | answer changed (non-robust) | answer changed (robust) | wrong after flip (non-robust / robust) |\n|---|---|---|---|---|---|"
        );
        for (v, prep) in vs.iter().zip(&preps) {
            for frac in [0.3, 0.5, 1.0] {
                let mut n = 0;
                let (mut ch_nr, mut ch_r, mut wr_nr, mut wr_r) = (0, 0, 0, 0);
                for p in prep.iter() {
                    let mut obs = prefix(&p.full, frac).unwrap();
                    let with_a: Vec<usize> = (0..obs.len())
                        .filter(|&i| obs[i].action.is_some())
                        .collect();
                    if with_a.is_empty() {
                        continue;
                    }
                    let cfg_r = RecognizerConfig {
                        value_evidence: ValueEvidence::Off,
                        ..d.clone()
                    };
                    let cfg_nr = RecognizerConfig {
                        robust: false,
                        ..cfg_r.clone()
                    };
                    let before_nr = recognize(&p.cached, &p.task.goals, &obs, &cfg_nr, None)
                        .unwrap()
                        .argmax;
                    let before_r = recognize(&p.cached, &p.task.goals, &obs, &cfg_r, None)
                        .unwrap()
                        .argmax;
                    let k = with_a[with_a.len() / 2];
                    let a = obs[k].action.unwrap();
                    obs[k].action = Some([-a[0], -a[1]]);
                    let after_nr = recognize(&p.cached, &p.task.goals, &obs, &cfg_nr, None)
                        .unwrap()
                        .argmax;
                    let after_r = recognize(&p.cached, &p.task.goals, &obs, &cfg_r, None)
                        .unwrap()
                        .argmax;
                    n += 1;
                    ch_nr += (before_nr != after_nr) as usize;
                    ch_r += (before_r != after_r) as usize;
                    wr_nr += (after_nr != p.case.truth) as usize;
                    wr_r += (after_r != p.case.truth) as usize;
                }
                println!(
                    "| {} | prefix | {frac} | {ch_nr}/{n} | {ch_r}/{n} | {wr_nr} / {wr_r} |",
                    v.name
                );
            }
        }
    }

    if want("table") || want("mismatch") {
        for (vi, (v, prep)) in vs.iter().zip(&preps).enumerate() {
            if !(want("table") && vi == 0 || want("mismatch") && vi > 0) {
                continue;
            }
            for (label, scorer, actions) in [
                ("loglik, actions + states", Scorer::Loglik, true),
                (
                    "states only (loglik scorer falls back to value)",
                    Scorer::Loglik,
                    false,
                ),
                ("gr_libs_l1 (actions)", Scorer::GrLibsL1, true),
            ] {
                println!(
                    "\n## Accuracy, agent {}, {label} (default settings)\n",
                    v.name
                );
                println!(
                    "| task | goals | mode | 0.3 | 0.5 | 0.7 | 0.9 | 1.0 |\n|---|---|---|---|---|---|---|---|"
                );
                let cfg = RecognizerConfig {
                    scorer,
                    ..d.clone()
                };
                let mut rows: Vec<(Obs, Vec<Vec<Score>>)> = Vec::new();
                for kind in [Obs::Prefix, Obs::Subset] {
                    rows.push((
                        kind,
                        FRACS
                            .iter()
                            .map(|f| run(prep, &cfg, kind, *f, actions))
                            .collect(),
                    ));
                }
                for (ti, t) in tasks.iter().enumerate() {
                    for (kind, res) in &rows {
                        let cells: Vec<String> =
                            res.iter().map(|r| format!("{:.2}", r[ti].acc())).collect();
                        println!(
                            "| {} | {} | {} | {} |",
                            t.name,
                            t.goals.len(),
                            if *kind == Obs::Prefix {
                                "prefix"
                            } else {
                                "subset"
                            },
                            cells.join(" | ")
                        );
                    }
                }
                for (kind, res) in &rows {
                    let cells: Vec<String> = res
                        .iter()
                        .map(|r| format!("{:.3}", total(r).acc()))
                        .collect();
                    println!(
                        "| all | | {} | {} |",
                        if *kind == Obs::Prefix {
                            "prefix"
                        } else {
                            "subset"
                        },
                        cells.join(" | ")
                    );
                }
            }
        }
    }
}
