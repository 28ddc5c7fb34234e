//! Parity with MuJoCo: replays every sequence of the recorded Gymnasium-Robotics PointMaze rollouts
//! (`tests/data/sim/mujoco_rollouts.csv`, a copy of the project's reference recording; or
//! `GDGR_PARITY_CSV`) and compares positions.
//!
//! Run `cargo test --release -p gdgr-sim --test parity -- --nocapture` to see the tables.

use std::path::PathBuf;

use gdgr_core::Maze;
use gdgr_core::consts::BALL_RADIUS;
use gdgr_sim::params::CONTACT_MARGIN;
use gdgr_sim::replay::{RolloutRow, read_csv, replay_seq, sequences};
use gdgr_sim::{ContactModel, Physics};

/// Contact-free steps agree to this (metres): f32 rounding of a position of a few metres
/// (ulp 2.4e-7..4.8e-7) accumulated over up to ~110 steps. Measured: 2.2e-6.
const FREE_FLIGHT_TOL: f64 = 5e-6;
/// Mean position error over the first 300 steps of all sequences (metres): the project's target.
const MEAN_TOL: f64 = 0.02;
/// Regression guard on the same mean: measured 2.0e-5 m (f32 rounding, amplified where a
/// trajectory grazes a wall corner); a wrong contact law gives 0.04 m and more.
const MEAN_GUARD: f64 = 1e-3;
/// The simulated penetration may exceed MuJoCo's at the same step by at most this (metres).
/// (An absolute 0.01 m bound is impossible with parity: MuJoCo itself sinks 0.048 m into a wall
/// when a 5.2 m/s ball is first detected in contact; see docs/SIMULATOR.md.)
const PENETRATION_TOL: f64 = 0.01;

fn csv_path() -> PathBuf {
    match std::env::var_os("GDGR_PARITY_CSV") {
        Some(p) => PathBuf::from(p),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/data/sim/mujoco_rollouts.csv"),
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Kind {
    Piecewise,
    RandomWalk,
    BangBang,
}

impl Kind {
    const ALL: [Kind; 3] = [Kind::Piecewise, Kind::RandomWalk, Kind::BangBang];
    fn name(self) -> &'static str {
        match self {
            Kind::Piecewise => "piecewise-constant",
            Kind::RandomWalk => "smooth random walk",
            Kind::BangBang => "bang-bang",
        }
    }
    /// From the actions: all saturated is bang-bang; few changes is piecewise-constant; else a walk.
    fn classify(seq: &[RolloutRow]) -> Kind {
        if seq
            .iter()
            .all(|r| r.ax.abs() >= 0.999 && r.ay.abs() >= 0.999)
        {
            return Kind::BangBang;
        }
        let changes = seq
            .windows(2)
            .filter(|w| w[0].ax != w[1].ax || w[0].ay != w[1].ay)
            .count();
        if changes * 10 <= seq.len() {
            Kind::Piecewise
        } else {
            Kind::RandomWalk
        }
    }
}

struct SeqStats {
    kind: Kind,
    seq: u32,
    /// Position error after t steps, t = 0..len.
    err: Vec<f64>,
    /// Simulated and MuJoCo penetration at each row.
    pen_sim: Vec<f64>,
    pen_mj: Vec<f64>,
    /// Rows before the first MuJoCo contact (their states come from free flight only).
    free_steps: usize,
}

fn run(model: ContactModel, maze: &Maze, rows: &[RolloutRow]) -> Vec<SeqStats> {
    let mut physics = Physics::with_model(maze, model);
    let mut out = Vec::new();
    for seq in sequences(rows).expect("parity data is well formed") {
        let mut pen_sim = Vec::with_capacity(seq.len());
        let sim = replay_seq(&mut physics, seq, |_, p| {
            pen_sim.push(f64::from(p.penetration()))
        })
        .expect("replay");
        let err: Vec<f64> = sim
            .iter()
            .zip(seq)
            .map(|(s, r)| (s.x - r.x).hypot(s.y - r.y))
            .collect();
        let clearance: Vec<f64> = seq
            .iter()
            .map(|r| f64::from(maze.distance_to_walls([r.x as f32, r.y as f32])))
            .collect();
        let pen_mj = clearance
            .iter()
            .map(|c| (f64::from(BALL_RADIUS) - c).max(0.0))
            .collect();
        // A contact at row t acts on the step t -> t+1, so rows 0..=first contact are force-free.
        let contact = f64::from(BALL_RADIUS) + CONTACT_MARGIN + 1e-6;
        let free_steps = clearance
            .iter()
            .position(|c| *c <= contact)
            .unwrap_or(seq.len() - 1);
        out.push(SeqStats {
            kind: Kind::classify(seq),
            seq: seq[0].seq,
            err,
            pen_sim,
            pen_mj,
            free_steps,
        });
    }
    out
}

fn mean(v: impl IntoIterator<Item = f64>) -> f64 {
    let (s, n) = v
        .into_iter()
        .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 { 0.0 } else { s / n as f64 }
}
fn max(v: impl IntoIterator<Item = f64>) -> f64 {
    v.into_iter().fold(0.0, f64::max)
}

struct Summary {
    mean_300: f64,
    max_free: f64,
    max_pen_excess: f64,
    max_pen_sim: f64,
    max_pen_mj: f64,
}

fn table(title: &str, stats: &[SeqStats]) -> Summary {
    println!("\n{title}");
    println!(
        "{:<20} {:>4} | {:>9} {:>9} | {:>9} {:>9} | {:>10} {:>9} | {:>8} {:>8} | {:>9} {:>5}",
        "kind",
        "seqs",
        "mean@100",
        "max@100",
        "mean@299",
        "max@299",
        "mean<=300",
        "max<=300",
        "pen sim",
        "pen mj",
        "free err",
        "free"
    );
    let row = |name: &str, s: &[&SeqStats]| {
        let at = |t: usize| {
            s.iter()
                .filter_map(move |x| x.err.get(t.min(x.err.len() - 1)).copied())
        };
        let first300 = || {
            s.iter()
                .flat_map(|x| x.err.iter().skip(1).take(300).copied())
        };
        let free = max(s
            .iter()
            .map(|x| max(x.err[..=x.free_steps].iter().copied())));
        println!(
            "{:<20} {:>4} | {:>9.2e} {:>9.2e} | {:>9.2e} {:>9.2e} | {:>10.2e} {:>9.2e} | {:>8.4} {:>8.4} | {:>9.2e} {:>5}",
            name,
            s.len(),
            mean(at(100)),
            max(at(100)),
            mean(at(299)),
            max(at(299)),
            mean(first300()),
            max(first300()),
            max(s.iter().flat_map(|x| x.pen_sim.iter().copied())),
            max(s.iter().flat_map(|x| x.pen_mj.iter().copied())),
            free,
            s.iter().map(|x| x.free_steps).min().unwrap_or(0),
        );
    };
    for k in Kind::ALL {
        let s: Vec<&SeqStats> = stats.iter().filter(|x| x.kind == k).collect();
        row(k.name(), &s);
    }
    let all: Vec<&SeqStats> = stats.iter().collect();
    row("all", &all);
    let worst = stats
        .iter()
        .map(|x| (x.seq, mean(x.err.iter().skip(1).take(300).copied())))
        .fold((0, 0.0), |b, (s, e)| if e > b.1 { (s, e) } else { b });
    println!(
        "worst sequence: seq {} (mean error {:.2e} m over its first 300 steps)",
        worst.0, worst.1
    );
    Summary {
        mean_300: mean(
            stats
                .iter()
                .flat_map(|x| x.err.iter().skip(1).take(300).copied()),
        ),
        max_free: max(stats
            .iter()
            .map(|x| max(x.err[..=x.free_steps].iter().copied()))),
        max_pen_excess: max(stats
            .iter()
            .flat_map(|x| x.pen_sim.iter().zip(&x.pen_mj).map(|(s, m)| s - m))),
        max_pen_sim: max(stats.iter().flat_map(|x| x.pen_sim.iter().copied())),
        max_pen_mj: max(stats.iter().flat_map(|x| x.pen_mj.iter().copied())),
    }
}

#[test]
fn replays_mujoco_rollouts() {
    let path = csv_path();
    assert!(
        path.is_file(),
        "parity data not found at {} (set GDGR_PARITY_CSV to the recorded MuJoCo rollouts csv)",
        path.display()
    );
    let rows = read_csv(&path).unwrap_or_else(|e| panic!("{e}"));
    let maze = Maze::builtin("four_rooms").unwrap();
    let seqs = sequences(&rows).unwrap();
    assert!(!seqs.is_empty(), "{} holds no sequence", path.display());
    println!(
        "{}: {} sequences, {} rows (errors in metres, penetration in metres)",
        path.display(),
        seqs.len(),
        rows.len()
    );

    let rapier = run(ContactModel::Rapier, &maze, &rows);
    let r = table(
        "rapier contact solver (comparison only, not asserted)",
        &rapier,
    );
    println!(
        "rapier solver: mean error over the first 300 steps {:.4} m, free flight {:.2e} m, max penetration {:.4} m",
        r.mean_300, r.max_free, r.max_pen_sim
    );

    let stats = run(ContactModel::Mujoco, &maze, &rows);
    let s = table("MuJoCo contact law on rapier (the simulator)", &stats);
    println!(
        "simulator: mean error over the first 300 steps {:.2e} m, free flight max {:.2e} m, \
         max penetration {:.4} m (MuJoCo's own {:.4} m), max excess over MuJoCo's {:.2e} m",
        s.mean_300, s.max_free, s.max_pen_sim, s.max_pen_mj, s.max_pen_excess
    );

    assert!(
        s.max_free <= FREE_FLIGHT_TOL,
        "free flight error {:.3e} m > {FREE_FLIGHT_TOL:e} m",
        s.max_free
    );
    assert!(
        s.mean_300 <= MEAN_TOL,
        "mean error over the first 300 steps {:.4} m > {MEAN_TOL} m",
        s.mean_300
    );
    assert!(
        s.mean_300 <= MEAN_GUARD,
        "mean error over the first 300 steps {:.2e} m > guard {MEAN_GUARD:e} m",
        s.mean_300
    );
    assert!(
        s.max_pen_excess <= PENETRATION_TOL,
        "a simulated step penetrates {:.4} m deeper than MuJoCo's at the same step (limit {PENETRATION_TOL} m)",
        s.max_pen_excess
    );
}
