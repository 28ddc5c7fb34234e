//! Prints SAC updates per second for each preset (set RAYON_NUM_THREADS to choose threads).
//! cargo run --release -p gdgr-learn --example bench -- [N [POLICY_DIR]]
//! With POLICY_DIR also the inference latency of that policy at 1, 8 and 64 goals.
fn main() {
    let n: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(500);
    if let Some(dir) = std::env::args().nth(2) {
        let (policy, _) = gdgr_learn::Policy::load(&dir).expect("policy");
        let obs = [-4.0f32, 4.0, 0.5, -0.3];
        for n in [1usize, 8, 64] {
            let goals: Vec<[f32; 2]> = (0..n)
                .map(|i| [-4.0 + (i % 9) as f32, 4.0 - (i / 9 % 9) as f32])
                .collect();
            let reps = 2000;
            let time = |f: &dyn Fn()| {
                let t0 = std::time::Instant::now();
                for _ in 0..reps {
                    f();
                }
                t0.elapsed().as_secs_f64() * 1e6 / reps as f64
            };
            let fwd = time(&|| drop(policy.forward(&[obs], &goals)));
            let ll = time(&|| drop(policy.log_likelihood(&obs, &[0.3, -0.2], &goals)));
            let v = time(&|| drop(policy.value(&[obs], &goals)));
            println!(
                "policy {dir}: {n:>2} goals: forward {fwd:.1} us, log_likelihood {ll:.1} us, value {v:.1} us"
            );
        }
    }
    for preset in ["paper", "fast"] {
        let cfg = gdgr_learn::LearnerConfig::preset(preset).expect("preset");
        let r = gdgr_learn::bench_detailed(&cfg, n).expect("bench");
        println!(
            "{preset}: {:.1} updates/s wall (median of 5 chunks; {:.2} ms), {:.1} updates per CPU-second, threads {}, ms by phase (target critic actor alpha polyak) {:.2?}",
            r.updates_per_sec,
            1e3 / r.updates_per_sec,
            r.updates_per_cpu_sec,
            r.threads,
            r.ms_by_phase
        );
    }
}
