//! `gdgr zoo ...`: the development zoo of observed agents that are not our policy
//! (`shared/zoo`): generate a set, list the sets found.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand, ValueEnum};
use gdgr_core::trajectory::TrajectoryError;
use gdgr_zoo::format::{NoiseSummary, set_paths};
use gdgr_zoo::{GenerateSpec, Style, ZooError, ZooSet};

use crate::exit::input;

#[derive(Subcommand, Debug)]
pub enum ZooCommand {
    /// Generate one set (map x style x noise levels) into <OUT>/<MAP>/<STYLE>.csv and .json.
    ///
    /// Per noise level, four_rooms gets 5 traces on the gr_libs tasks L1..L5 (start cell (1,1))
    /// and 15 on random tasks (3-8 free goal cells, another start cell); obstacles 4 + 6; other
    /// maps 10 random. Start and true goal are their cells' centres + U(-0.25, 0.25) per axis.
    /// The tasks depend on --map and --seed only: every style sees the same tasks. Seeded and
    /// deterministic: the same arguments write the same bytes. Failed traces are kept.
    ///
    /// Styles:
    ///
    /// pd-expert: our own PD expert (the model's expert): 4-connected BFS, line-of-sight
    /// shortcut, saturating PD, Gaussian action noise.
    ///
    /// waypoint: a planner-driven agent: A* over 8-connected cells with random tie-breaks (its
    /// own routes), pure pursuit of a point 0.6 m ahead, cruise speed 1.6-2.4 m/s slowing near
    /// the goal, velocity P control; Gaussian action noise.
    ///
    /// detour: a suboptimal agent: in 60% of episodes a detour through a far-off free cell,
    /// random stops of 10-40 steps, PD on the cell centres of a 4-connected BFS path (no
    /// shortcuts); Gaussian action noise.
    ///
    /// policy: another trained goal-conditioned policy (--policy DIR, stored as style --name),
    /// sampling its own stochastic actions: one noise level, recorded as 0.
    Generate(ZooGenerateArgs),
    /// List every set under a folder: map, style, traces, success rate per noise level, rows and
    /// file sizes. Each set is read and validated; exit code 2 if one is invalid.
    List(ZooListArgs),
}

/// The agent styles of `gdgr zoo generate`.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum StyleArg {
    /// Our PD expert (BFS, line-of-sight shortcut, saturating PD).
    PdExpert,
    /// 8-connected A* with random tie-breaks, pure pursuit, velocity P control.
    Waypoint,
    /// Detours through a far-off cell, hesitations, PD on 4-connected cell centres.
    Detour,
    /// The waypoint agent, but half its episodes first drive to a random cell (an errand).
    Errand,
    /// A trained GC policy from --policy, stored under --name.
    Policy,
}

#[derive(Args, Debug)]
pub struct ZooGenerateArgs {
    /// Maze: a built-in (four_rooms, obstacles, empty or open, medium, large), or NAME for
    /// config/mazes/NAME.txt.
    #[arg(long, default_value = "four_rooms")]
    pub map: String,
    /// Agent style (see above).
    #[arg(long, value_enum)]
    pub style: StyleArg,
    /// Policy folder (policy.json, actor.bpk, critic.bpk) for --style policy.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Style name a policy is stored under, e.g. sac-seed7 (required with --style policy).
    #[arg(long)]
    pub name: Option<String>,
    /// Comma-separated action-noise standard deviations, one block of traces each
    /// (default 0,0.1,0.3; a policy takes none: its own sampling, noise 0).
    #[arg(long, allow_hyphen_values = true)]
    pub noise: Option<String>,
    /// Output root: files go to <OUT>/<MAP>/<STYLE>.{csv,json}.
    #[arg(long, default_value = "tests/data/zoo")]
    pub out: PathBuf,
    /// Seed of the tasks and of every episode.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// gr_libs-task traces per noise level (default: 5 on four_rooms, 4 on obstacles, else 0).
    #[arg(long)]
    pub gr_libs_traces: Option<usize>,
    /// Random-task traces per noise level (default: 15 on four_rooms, 6 on obstacles, else 10).
    #[arg(long)]
    pub random_traces: Option<usize>,
    /// Episode step limit.
    #[arg(long, default_value_t = gdgr_zoo::agents::MAX_STEPS)]
    pub max_steps: u32,
}

#[derive(Args, Debug)]
pub struct ZooListArgs {
    /// Zoo root folder.
    #[arg(long, default_value = "tests/data/zoo")]
    pub dir: PathBuf,
}

pub fn zoo_main(cmd: ZooCommand) -> anyhow::Result<()> {
    match cmd {
        ZooCommand::Generate(a) => generate(&a),
        ZooCommand::List(a) => list(&a),
    }
}

/// Bad arguments and bad files are the user's input (exit code 2); the rest is a failure.
fn zoo_err(e: ZooError) -> anyhow::Error {
    match e {
        ZooError::Trajectory(TrajectoryError::Io { .. }) => anyhow::Error::new(e),
        ZooError::Invalid { .. }
        | ZooError::Json { .. }
        | ZooError::Csv { .. }
        | ZooError::Manifest { .. }
        | ZooError::Trajectory(_) => input(e),
        e => anyhow::Error::new(e),
    }
}

fn parse_noise(s: &str) -> anyhow::Result<Vec<f32>> {
    s.split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<f32>()
                .ok()
                .filter(|v| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| {
                    input(format!(
                        "--noise: {t:?} is not a number >= 0 (give e.g. 0,0.1,0.3)"
                    ))
                })
        })
        .collect()
}

fn spec(a: &ZooGenerateArgs) -> anyhow::Result<GenerateSpec> {
    let style = match a.style {
        StyleArg::PdExpert => Style::PdExpert,
        StyleArg::Waypoint => Style::Waypoint,
        StyleArg::Detour => Style::Detour,
        StyleArg::Errand => Style::Errand,
        StyleArg::Policy => {
            let (Some(dir), Some(name)) = (&a.policy, &a.name) else {
                return Err(input(
                    "--style policy needs --policy DIR and --name NAME (the style it is stored under, e.g. sac-seed7)",
                ));
            };
            Style::Policy {
                dir: dir.clone(),
                name: name.clone(),
            }
        }
    };
    if a.style != StyleArg::Policy && (a.policy.is_some() || a.name.is_some()) {
        return Err(input("--policy and --name go with --style policy only"));
    }
    let mut spec = GenerateSpec::new(&a.map, style);
    if let Some(n) = &a.noise {
        spec.noise = parse_noise(n)?;
    }
    if let Some(n) = a.gr_libs_traces {
        spec.gr_libs_traces = n;
    }
    if let Some(n) = a.random_traces {
        spec.random_traces = n;
    }
    spec.seed = a.seed;
    spec.max_steps = a.max_steps;
    Ok(spec)
}

fn size(path: &Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

fn human(bytes: u64) -> String {
    if bytes >= 1 << 20 {
        format!("{:.2} MB", bytes as f64 / (1 << 20) as f64)
    } else {
        format!("{:.1} KB", bytes as f64 / 1024.0)
    }
}

fn noise_table(levels: &[NoiseSummary]) {
    println!(
        "  {:>6}  {:>6}  {:>14}  {:>7}  {:>10}",
        "noise", "traces", "success", "rows", "mean_steps"
    );
    for s in levels {
        println!(
            "  {:>6}  {:>6}  {:>7} ({:>3.0}%)  {:>7}  {:>10.1}",
            s.noise,
            s.traces,
            format!("{}/{}", s.successes, s.traces),
            100.0 * s.success_rate(),
            s.rows,
            s.rows as f64 / s.traces.max(1) as f64
        );
    }
}

fn generate(a: &ZooGenerateArgs) -> anyhow::Result<()> {
    let spec = spec(a)?;
    let n = spec.n_traces();
    let bar = indicatif::ProgressBar::new(n as u64).with_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} zoo [{bar:30}] {pos}/{len} traces, {elapsed} (eta {eta})",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let t0 = std::time::Instant::now();
    let set = gdgr_zoo::generate(&spec, |k| bar.set_position(k as u64));
    bar.finish_and_clear();
    let set = set.map_err(zoo_err)?;
    gdgr_zoo::write_set(&a.out, &set).map_err(zoo_err)?;
    let (csv, json) = set_paths(&a.out, &set.manifest.map, &set.manifest.style);
    print_set(&set, &csv, &json);
    println!("  generated in {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}

fn print_set(set: &ZooSet, csv: &Path, json: &Path) {
    let ok = set.traces.iter().filter(|t| t.meta.success).count();
    println!(
        "{}/{}: {} traces, {} succeeded ({:.0}%), {} rows; {} ({}), {} ({})",
        set.manifest.map,
        set.manifest.style,
        set.traces.len(),
        ok,
        100.0 * ok as f64 / set.traces.len().max(1) as f64,
        set.rows(),
        csv.display(),
        human(size(csv)),
        json.display(),
        human(size(json))
    );
    noise_table(&set.by_noise());
}

fn list(a: &ZooListArgs) -> anyhow::Result<()> {
    let maps = gdgr_zoo::list_maps(&a.dir).map_err(input)?;
    if maps.is_empty() {
        println!("no zoo sets under {}", a.dir.display());
        return Ok(());
    }
    let (mut bad, mut sets, mut total) = (0usize, 0usize, 0u64);
    for map in &maps {
        for style in gdgr_zoo::list_styles(&a.dir, map).map_err(input)? {
            sets += 1;
            let (csv, json) = set_paths(&a.dir, map, &style);
            total += size(&csv) + size(&json);
            match gdgr_zoo::read_set(&a.dir, map, &style) {
                Ok(set) => print_set(&set, &csv, &json),
                Err(e) => {
                    bad += 1;
                    println!("{map}/{style}: INVALID: {e}");
                }
            }
        }
    }
    println!(
        "{sets} set{} under {}, {} in all",
        if sets == 1 { "" } else { "s" },
        a.dir.display(),
        human(total)
    );
    if bad > 0 {
        return Err(input(format!(
            "{bad} of {sets} sets under {} are invalid",
            a.dir.display()
        )));
    }
    Ok(())
}
