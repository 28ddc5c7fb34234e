//! Prints SAC updates per second for each preset.
//! cargo run --release -p gdgr-learn --example bench -- [N]
fn main() {
    let n: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(500);
    for preset in ["paper", "fast"] {
        let ups = gdgr_learn::bench_updates(preset, n).expect("bench");
        println!("{preset}: {ups:.1} updates/s ({:.2} ms/update) over {n} updates", 1000.0 / ups);
    }
}
