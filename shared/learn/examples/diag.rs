//! Success by (start room, goal room) of a checkpoint or an exported policy on four_rooms.
//! cargo run --release -p gdgr-learn --example diag -- DIR [EPISODES]
use gdgr_core::{EnvConfig, Maze};
use gdgr_learn::{Policy, Trainer, evaluate_episodes};

fn room(p: [f32; 2]) -> usize {
    (if p[0] < 0.0 { 0 } else { 1 }) + (if p[1] > 0.0 { 0 } else { 2 })
}

fn main() {
    let dir = std::env::args().nth(1).expect("DIR");
    let n: usize = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1000);
    let (policy, maze, env) = if std::path::Path::new(&dir).join("policy.json").exists() {
        let (p, m) = Policy::load(&dir).unwrap();
        (p, Maze::parse(&m.map, &m.maze_ascii).unwrap(), m.env)
    } else {
        let t = Trainer::load(&dir).unwrap();
        (t.policy(), t.maze.clone(), t.env_cfg.clone())
    };
    let _ = EnvConfig::default();
    let eps = evaluate_episodes(&policy, &maze, &env, n, 20240917).unwrap();
    let mut cnt = [[0usize; 4]; 4];
    let mut ok = [[0usize; 4]; 4];
    for e in &eps {
        let (a, b) = (room(e.start), room(e.goal));
        cnt[a][b] += 1;
        ok[a][b] += e.success as usize;
    }
    println!("success by start room (rows) x goal room (cols); rooms 0=NW 1=NE 2=SW 3=SE");
    for a in 0..4 {
        let row: Vec<String> = (0..4)
            .map(|b| {
                format!(
                    "{:>5.2} ({:>3})",
                    ok[a][b] as f32 / cnt[a][b].max(1) as f32,
                    cnt[a][b]
                )
            })
            .collect();
        println!("{a}: {}", row.join("  "));
    }
    let total = eps.iter().filter(|e| e.success).count() as f32 / eps.len() as f32;
    println!("overall {total:.3}");
    for e in eps.iter().filter(|e| !e.success).take(12) {
        println!(
            "fail start ({:.2},{:.2}) goal ({:.2},{:.2}) end ({:.2},{:.2})",
            e.start[0], e.start[1], e.goal[0], e.goal[1], e.end[0], e.end[1]
        );
    }
}
