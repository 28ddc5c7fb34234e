//! Inverse dynamics of the Point Maze ball: the action that took one observed state to the next.
//!
//! The simulator (MuJoCo's Euler with implicit joint damping) steps
//! `v' = v_c + h (100 a - b v_c + f_c) / (m + h b)`, `x' = x + h v'`, with `v_c` the velocity
//! clipped to +-5 m/s and `f_c` the wall contact force. Away from walls (`f_c = 0`) this inverts
//! exactly: `a = ((m + h b)(v' - v_c) / h + b v_c) / 100`. Because the dynamics are deterministic
//! and this map is one-to-one, `p(s' | s, g) = p(a* | s, g) |da/ds'|` with a Jacobian that does
//! not depend on the goal: two consecutive states carry exactly the evidence of the action between
//! them. The recognizer uses this for state-only feeds.

use gdgr_core::Maze;
use gdgr_core::consts::{
    ACTION_GEAR, ACTION_LIMIT, BALL_MASS, BALL_RADIUS, DT, JOINT_DAMPING, VELOCITY_LIMIT,
};

/// A recovered component further than this beyond +-1 means a force other than the action acted
/// (a wall, or other dynamics): no action is inferred.
pub const ACTION_SLACK: f64 = 0.02;
/// Recovered components within this of +-1 are taken as clipped (exactly +-1): the inversion of
/// f32 states is accurate to about 1e-4.
pub const SNAP_TO_BOUND: f64 = 1e-3;
/// The position update must agree with `x' = x + h v'` to this (metres), else the pair is not one
/// simulator step apart.
pub const POSITION_TOL: f64 = 1e-4;
/// No action is inferred within this of a wall surface (metres; contact starts at the radius
/// plus MuJoCo's 0.002 m margin).
pub const WALL_CLEARANCE: f32 = BALL_RADIUS + 0.02;

/// The action taken in `s` that produced `s_next` one step later, or `None` when the pair is not
/// explained by an action alone (near a wall, inconsistent positions, a force beyond the bounds).
/// With a maze, states near walls are skipped; without one, only the consistency checks apply.
pub fn infer_action(maze: Option<&Maze>, s: [f32; 4], s_next: [f32; 4]) -> Option<[f32; 2]> {
    if let Some(m) = maze
        && (m.distance_to_walls([s[0], s[1]]) < WALL_CLEARANCE
            || m.distance_to_walls([s_next[0], s_next[1]]) < WALL_CLEARANCE)
    {
        return None;
    }
    let (m, b, h, gear) = (
        BALL_MASS as f64,
        JOINT_DAMPING as f64,
        DT as f64,
        ACTION_GEAR as f64,
    );
    let lim = ACTION_LIMIT as f64;
    let mut a = [0.0f32; 2];
    for j in 0..2 {
        let x = s[j] as f64;
        let x1 = s_next[j] as f64;
        let vc = (s[2 + j] as f64).clamp(-(VELOCITY_LIMIT as f64), VELOCITY_LIMIT as f64);
        let v1 = s_next[2 + j] as f64;
        if (x1 - x - h * v1).abs() > POSITION_TOL {
            return None;
        }
        let aj = ((m + h * b) * (v1 - vc) / h + b * vc) / gear;
        if aj.abs() > lim + ACTION_SLACK {
            return None;
        }
        let aj = if aj.abs() >= lim - SNAP_TO_BOUND {
            lim.copysign(aj)
        } else {
            aj
        };
        a[j] = aj as f32;
    }
    Some(a)
}

/// The position one step after state `s` under action `a`, away from walls (the forward map
/// the inversion above inverts): `v' = v_c + h (100 a - b v_c) / (m + h b)`, `x' = x + h v'`.
/// Used to recover the state a Gymnasium logger leaves out (the one after the last action).
pub fn predict_position(s: [f32; 4], a: [f32; 2]) -> [f32; 2] {
    let (m, b, h, gear) = (
        BALL_MASS as f64,
        JOINT_DAMPING as f64,
        DT as f64,
        ACTION_GEAR as f64,
    );
    let lim = ACTION_LIMIT as f64;
    let mut p = [0.0f32; 2];
    for j in 0..2 {
        let vc = (s[2 + j] as f64).clamp(-(VELOCITY_LIMIT as f64), VELOCITY_LIMIT as f64);
        let aj = (a[j] as f64).clamp(-lim, lim);
        let v1 = vc + h * (gear * aj - b * vc) / (m + h * b);
        p[j] = (s[j] as f64 + h * v1) as f32;
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use gdgr_core::{EnvConfig, GoalMode, StartMode};
    use gdgr_sim::PointMazeEnv;

    #[test]
    fn recovers_the_simulators_actions_away_from_walls() {
        let maze = Maze::builtin("four_rooms").unwrap();
        let start = [-4.0, 4.0];
        let cfg = EnvConfig {
            goal: GoalMode::Fixed([4.0, -4.0]),
            start: StartMode::Fixed(start),
            ..Default::default()
        };
        let mut env = PointMazeEnv::new(&maze, cfg, 0).unwrap();
        let mut s = env.reset_to(start, [4.0, -4.0]).unwrap().observation;
        let (mut checked, mut skipped) = (0, 0);
        for t in 0..300 {
            // Interior, clipped and beyond-bound (clipped by the env) actions.
            let a = [
                ((t as f32) * 0.37).sin() * 1.3,
                ((t as f32) * 0.11).cos() * 0.8,
            ];
            let s1 = env.step(a).unwrap().obs.observation;
            match infer_action(Some(&maze), s, s1) {
                Some(got) => {
                    for j in 0..2 {
                        let want = a[j].clamp(-1.0, 1.0);
                        assert!((got[j] - want).abs() < 2e-3, "t {t}: {got:?} vs {a:?}");
                    }
                    checked += 1;
                }
                None => skipped += 1,
            }
            s = s1;
        }
        assert!(checked > 100, "checked {checked}, skipped {skipped}");
        // The forward map agrees with the simulator away from walls.
        let s0 = env.reset_to([-4.0, 4.0], [4.0, -4.0]).unwrap().observation;
        let a = [0.6, -0.3];
        let s1 = env.step(a).unwrap().obs.observation;
        let p = predict_position(s0, a);
        assert!(
            (p[0] - s1[0]).abs() < 1e-4 && (p[1] - s1[1]).abs() < 1e-4,
            "{p:?} vs {s1:?}"
        );
        // Not one step apart: refused.
        assert!(infer_action(None, [0.0, 0.0, 1.0, 0.0], [0.5, 0.0, 1.0, 0.0]).is_none());
    }
}
