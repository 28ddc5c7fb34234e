//! `gdgr fuzz`: runs the fuzz targets of gdgr-fuzz, one after another, with a progress bar, and
//! prints cases/s and panics per target.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use gdgr_fuzz::driver::HANG_AFTER;
use gdgr_fuzz::{Report, RunConfig, Target};

use crate::exit::input;

/// A case this slow has its input saved beside the findings (`<target>-slowest-case<N>.bin`).
const SLOW_CASE: Duration = Duration::from_secs(1);

#[derive(Args, Debug)]
pub struct FuzzArgs {
    /// The target to run, or `all` (every target, one after another). `--list` names them.
    #[arg(long, default_value = "all")]
    target: String,
    /// Cases per target.
    #[arg(long, default_value_t = 10_000_000)]
    cases: u64,
    /// Seed of the cases: the same seed runs the same cases (a finding's case number reproduces
    /// it).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder for the inputs that made a target panic or hang (`<target>-case<N>.bin`).
    #[arg(long, default_value = "runs/fuzz")]
    out: PathBuf,
    /// A case running longer than this many seconds is a hang: its input is saved and the
    /// command ends with exit code 1.
    #[arg(long, default_value_t = HANG_AFTER.as_secs())]
    hang_secs: u64,
    /// List the targets and what each feeds its input to, then exit.
    #[arg(long)]
    list: bool,
    /// Run one saved input (e.g. a finding) through --target once instead: exit code 1 if it
    /// still panics, 0 if not (to check a fix).
    #[arg(long, value_name = "FILE")]
    replay: Option<PathBuf>,
}

pub fn fuzz(args: &FuzzArgs) -> anyhow::Result<()> {
    let all = gdgr_fuzz::targets();
    if args.list {
        for t in &all {
            println!("{:<26} {}", t.name, t.about);
        }
        return Ok(());
    }
    let chosen: Vec<Target> = if args.target == "all" {
        all
    } else {
        let names: Vec<&str> = all.iter().map(|t| t.name).collect();
        vec![gdgr_fuzz::find(&args.target).ok_or_else(|| {
            input(format!(
                "--target {:?}: no such target; known: all, {}",
                args.target,
                names.join(", ")
            ))
        })?]
    };
    if let Some(file) = &args.replay {
        let [t] = chosen.as_slice() else {
            return Err(input("--replay needs one --target, not all"));
        };
        let bytes =
            std::fs::read(file).map_err(|e| input(format!("--replay {}: {e}", file.display())))?;
        return match gdgr_fuzz::driver::replay(t, &bytes) {
            None => {
                println!(
                    "{}: {} ({} bytes): no panic",
                    t.name,
                    file.display(),
                    bytes.len()
                );
                Ok(())
            }
            Some(message) => anyhow::bail!(
                "{}: {} ({} bytes) panics: {message}",
                t.name,
                file.display(),
                bytes.len()
            ),
        };
    }
    if args.hang_secs == 0 {
        return Err(input("--hang-secs must be at least 1"));
    }
    let cfg = RunConfig {
        cases: args.cases,
        seed: args.seed,
        out: args.out.clone(),
        hang_after: Some(Duration::from_secs(args.hang_secs)),
    };
    println!(
        "{:<26} {:>12} {:>12} {:>8} {:>10}",
        "target", "cases", "cases/s", "panics", "slowest"
    );
    let mut reports: Vec<Report> = Vec::new();
    for t in &chosen {
        let bar = indicatif::ProgressBar::new(cfg.cases);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg:<26} {bar:30} {human_pos}/{human_len} cases, {per_sec}, eta {eta}",
            )
            .expect("valid template"),
        );
        bar.set_message(t.name);
        // Without a terminal (a log file), a line per tenth instead of the bar.
        let tty = std::io::stderr().is_terminal();
        let tenth = (cfg.cases / 10).max(1);
        let mut next_line = tenth;
        let report = gdgr_fuzz::run_target(t, &cfg, &mut |done| {
            bar.set_position(done);
            if !tty && done >= next_line && done < cfg.cases {
                eprintln!("  {}: {done}/{} cases", t.name, cfg.cases);
                next_line = (done / tenth + 1) * tenth;
            }
        })?;
        bar.finish_and_clear();
        println!(
            "{:<26} {:>12} {:>12.0} {:>8} {:>8.1}ms",
            report.target,
            report.cases,
            report.cases_per_sec(),
            report.panics,
            report.slowest.as_secs_f64() * 1e3
        );
        if report.slowest >= SLOW_CASE {
            let path = cfg.out.join(format!(
                "{}-slowest-case{}.bin",
                t.name, report.slowest_case
            ));
            std::fs::create_dir_all(&cfg.out)
                .and_then(|()| std::fs::write(&path, &report.slowest_input))
                .map_err(|e| {
                    anyhow::anyhow!("saving the slowest input to {}: {e}", path.display())
                })?;
            println!(
                "  slow: case {} took {:.1} s ({} bytes; saved in {})",
                report.slowest_case,
                report.slowest.as_secs_f64(),
                report.slowest_input.len(),
                path.display()
            );
        }
        for f in &report.findings {
            println!(
                "  PANIC {} case {}: {} (input saved in {})",
                f.target,
                f.case,
                f.message.lines().next().unwrap_or(""),
                f.path.display()
            );
        }
        tracing::info!(
            target = report.target,
            cases = report.cases,
            cases_per_sec = report.cases_per_sec(),
            panics = report.panics,
            "fuzz target done"
        );
        reports.push(report);
    }
    let panics: u64 = reports.iter().map(|r| r.panics).sum();
    let cases: u64 = reports.iter().map(|r| r.cases).sum();
    println!(
        "{} target{}, {cases} cases, seed {}: {panics} panic{}",
        reports.len(),
        if reports.len() == 1 { "" } else { "s" },
        args.seed,
        if panics == 1 { "" } else { "s" }
    );
    if panics > 0 {
        let saved: Vec<String> = reports
            .iter()
            .flat_map(|r| &r.findings)
            .map(|f| f.path.display().to_string())
            .collect();
        anyhow::bail!(
            "{panics} case{} panicked; inputs saved: {}",
            if panics == 1 { "" } else { "s" },
            saved.join(", ")
        );
    }
    Ok(())
}
