//! MuJoCo's soft wall contact for the ball, reproduced exactly (in f64).
//!
//! Gymnasium-Robotics builds every wall cell as its own 1 x 1 m box geom, and MuJoCo makes one
//! frictionless (condim 1) contact per box whose surface is within [`CONTACT_MARGIN`] of the ball.
//! Each contact is a soft constraint (`solref`, `solimp`); MuJoCo's solver finds the acceleration
//! that minimises `0.5 |a - a0|_M^2 + sum_i 0.5 D_i [n_i.a - aref_i]_-^2`, a tiny convex problem
//! here (2 degrees of freedom, at most a few contacts), solved exactly by enumerating active sets.
//! Per-cell boxes matter: where two boxes meet along a flat wall MuJoCo sees the second box's
//! corner as well, which kicks the ball off the wall; merged rectangles do not reproduce that.

use gdgr_core::Maze;
use gdgr_core::consts::{BALL_MASS, BALL_RADIUS, CELL_SIZE, DT, WALL_HALF_EXTENT};

use crate::params::{CONTACT_MARGIN, MJ_MINVAL, SOLIMP, SOLREF_DAMPRATIO, SOLREF_TIMECONST};

/// Upper bound on simultaneous contacts: the 3 x 3 cells around the ball.
pub(crate) const MAX_CONTACTS: usize = 9;

/// One ball-wall contact: surface distance (negative when overlapping) and the unit normal from the
/// wall to the ball.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Contact {
    pub dist: f64,
    pub normal: [f64; 2],
}

/// The wall cells of a maze as MuJoCo sees them: one box per cell.
#[derive(Clone, Debug)]
pub(crate) struct WallCells {
    width: i64,
    height: i64,
    walls: Vec<bool>,
    half_w: f64,
    half_h: f64,
    /// How many cells around the ball's cell can be within reach of a contact.
    reach: i64,
}

impl WallCells {
    pub fn new(maze: &Maze) -> Self {
        let (w, h) = (maze.width(), maze.height());
        let mut walls = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                walls.push(maze.is_wall(gdgr_core::Cell::new(x, y)));
            }
        }
        let cell = f64::from(CELL_SIZE);
        let reach = ((f64::from(BALL_RADIUS) + CONTACT_MARGIN) / cell)
            .ceil()
            .max(1.0) as i64;
        Self {
            width: w as i64,
            height: h as i64,
            walls,
            half_w: w as f64 * cell / 2.0,
            half_h: h as f64 * cell / 2.0,
            reach,
        }
    }

    fn is_wall(&self, x: i64, y: i64) -> bool {
        x >= 0
            && y >= 0
            && x < self.width
            && y < self.height
            && self.walls[(y * self.width + x) as usize]
    }

    /// Calls `f(box_centre)` for every wall cell that could touch a ball centred at `p`.
    #[inline]
    fn for_each_wall_near(&self, p: [f64; 2], mut f: impl FnMut([f64; 2])) {
        let cell = f64::from(CELL_SIZE);
        let fx = ((p[0] + self.half_w) / cell).floor();
        let fy = ((self.half_h - p[1]) / cell).floor();
        // Far outside the map (or not finite): nothing to touch.
        if !(fx.is_finite() && fy.is_finite())
            || fx < -(self.reach as f64) - 1.0
            || fy < -(self.reach as f64) - 1.0
            || fx > (self.width + self.reach) as f64
            || fy > (self.height + self.reach) as f64
        {
            return;
        }
        let (cx, cy) = (fx as i64, fy as i64);
        for y in cy - self.reach..=cy + self.reach {
            for x in cx - self.reach..=cx + self.reach {
                if self.is_wall(x, y) {
                    f([
                        (x as f64 + 0.5) * cell - self.half_w,
                        self.half_h - (y as f64 + 0.5) * cell,
                    ]);
                }
            }
        }
    }

    /// The contacts of a ball centred at `p` (MuJoCo `mjraw_SphereBox` in the plane); returns how
    /// many were written to `out`.
    #[inline]
    pub fn contacts(&self, p: [f64; 2], out: &mut [Contact; MAX_CONTACTS]) -> usize {
        let mut n = 0;
        self.for_each_wall_near(p, |c| {
            if let Some(k) = sphere_box(p, c, f64::from(WALL_HALF_EXTENT))
                && n < MAX_CONTACTS
            {
                out[n] = k;
                n += 1;
            }
        });
        n
    }

    /// Signed distance from `p` to the nearest wall surface among the cells within reach
    /// (negative inside a wall); `f64::INFINITY` when no wall is that close.
    pub fn clearance(&self, p: [f64; 2]) -> f64 {
        let mut best = f64::INFINITY;
        let h = f64::from(WALL_HALF_EXTENT);
        self.for_each_wall_near(p, |c| {
            let dx = (p[0] - c[0]).abs() - h;
            let dy = (p[1] - c[1]).abs() - h;
            let outside = (dx.max(0.0).powi(2) + dy.max(0.0).powi(2)).sqrt();
            best = best.min(outside + dx.max(dy).min(0.0));
        });
        best
    }
}

/// Ball (radius [`BALL_RADIUS`]) against an axis-aligned box of half extent `half` centred at `c`.
#[inline]
fn sphere_box(p: [f64; 2], c: [f64; 2], half: f64) -> Option<Contact> {
    let r = f64::from(BALL_RADIUS);
    let local = [p[0] - c[0], p[1] - c[1]];
    let clamped = [local[0].clamp(-half, half), local[1].clamp(-half, half)];
    let to_box = [clamped[0] - local[0], clamped[1] - local[1]];
    let d = (to_box[0] * to_box[0] + to_box[1] * to_box[1]).sqrt();
    if d - r > CONTACT_MARGIN {
        return None;
    }
    if d <= MJ_MINVAL {
        // Centre inside the box: push out through the nearest face. (MuJoCo's 3-D version would
        // pick the box's bottom face, level with the ball's centre; the ball can never get this
        // deep at these speeds, so this branch only keeps odd states well defined.)
        let faces = [
            half + local[0],
            half - local[0],
            half + local[1],
            half - local[1],
        ];
        let normals = [[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]];
        let (k, closest) =
            faces
                .iter()
                .copied()
                .enumerate()
                .fold(
                    (0, f64::INFINITY),
                    |b, (i, f)| if f < b.1 { (i, f) } else { b },
                );
        return Some(Contact {
            dist: -closest - r,
            normal: normals[k],
        });
    }
    Some(Contact {
        dist: d - r,
        normal: [-to_box[0] / d, -to_box[1] / d],
    })
}

/// MuJoCo's impedance `d(pos)` (`getimpedance`): d0 at the margin rising to d_width over `width`.
#[inline]
fn impedance(dist: f64) -> f64 {
    let [d0, dw, width, mid, power] = SOLIMP;
    if d0 == dw || width <= MJ_MINVAL {
        return 0.5 * (d0 + dw);
    }
    let x = ((dist - CONTACT_MARGIN) / width).abs();
    if x >= 1.0 {
        return dw;
    }
    if x <= 0.0 {
        return d0;
    }
    let y = if x <= mid {
        x.powf(power) / mid.powf(power - 1.0)
    } else {
        1.0 - (1.0 - x).powf(power) / (1.0 - mid).powf(power - 1.0)
    };
    d0 + y * (dw - d0)
}

/// The contact force (newtons, world frame) MuJoCo applies to the ball this step.
///
/// `vel` is the (clipped) velocity at the start of the step and `a0` the unconstrained
/// acceleration `(actuator force - damping * vel) / mass`.
pub(crate) fn contact_force(vel: [f64; 2], a0: [f64; 2], contacts: &[Contact]) -> [f64; 2] {
    if contacts.is_empty() {
        return [0.0; 2];
    }
    let m = f64::from(BALL_MASS);
    let [_, dw, ..] = SOLIMP;
    let timeconst = SOLREF_TIMECONST.max(2.0 * f64::from(DT));
    let k = 1.0 / (dw * dw * timeconst * timeconst * SOLREF_DAMPRATIO * SOLREF_DAMPRATIO);
    let b = 2.0 / (dw * timeconst);
    // The ball's "inverse weight" (diagApprox): 1/m for a body with slide joints only.
    let inv_weight = 1.0 / m;
    let mut rows = [(0.0f64, 0.0f64, 0.0f64, 0.0f64); MAX_CONTACTS]; // (nx, ny, aref, D)
    for (row, c) in rows.iter_mut().zip(contacts) {
        let imp = impedance(c.dist);
        let vn = c.normal[0] * vel[0] + c.normal[1] * vel[1];
        let aref = -b * vn - k * imp * (c.dist - CONTACT_MARGIN);
        let r = ((1.0 - imp) * inv_weight / imp).max(MJ_MINVAL);
        *row = (c.normal[0], c.normal[1], aref, 1.0 / r);
    }
    let rows = &rows[..contacts.len()];
    let a = solve(m, a0, rows);
    [m * (a[0] - a0[0]), m * (a[1] - a0[1])]
}

/// Minimises `0.5 m |a - a0|^2 + sum_i 0.5 D_i min(0, n_i.a - aref_i)^2` exactly: the unique
/// minimiser is the active set whose linear solution is consistent with it.
fn solve(m: f64, a0: [f64; 2], rows: &[(f64, f64, f64, f64)]) -> [f64; 2] {
    let n = rows.len();
    let mut best = ([a0[0], a0[1]], f64::INFINITY);
    for mask in 0u32..(1u32 << n) {
        let (mut h00, mut h01, mut h11) = (m, 0.0, m);
        let (mut g0, mut g1) = (m * a0[0], m * a0[1]);
        for (i, &(nx, ny, aref, d)) in rows.iter().enumerate() {
            if mask & (1 << i) != 0 {
                h00 += d * nx * nx;
                h01 += d * nx * ny;
                h11 += d * ny * ny;
                g0 += d * aref * nx;
                g1 += d * aref * ny;
            }
        }
        let det = h00 * h11 - h01 * h01;
        let a = [(h11 * g0 - h01 * g1) / det, (h00 * g1 - h01 * g0) / det];
        // Worst violation of the active-set conditions, relative to the row's scale.
        let mut violation = 0.0f64;
        for (i, &(nx, ny, aref, _)) in rows.iter().enumerate() {
            let jar = nx * a[0] + ny * a[1] - aref;
            let scale = 1.0 + aref.abs();
            let v = if mask & (1 << i) != 0 {
                jar.max(0.0)
            } else {
                (-jar).max(0.0)
            };
            violation = violation.max(v / scale);
        }
        if violation <= 1e-12 {
            return a;
        }
        if violation < best.1 {
            best = (a, violation);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impedance_follows_solimp() {
        assert_eq!(impedance(CONTACT_MARGIN - 0.01), 0.95);
        assert!((impedance(CONTACT_MARGIN - 0.0005) - 0.925).abs() < 1e-12);
        assert_eq!(impedance(CONTACT_MARGIN), 0.9);
    }

    #[test]
    fn single_contact_blends_reference_and_free_acceleration() {
        // One active contact: n.a = d * aref + (1 - d) * n.a0 (MuJoCo's closed form).
        let c = Contact {
            dist: -0.02,
            normal: [0.0, -1.0],
        };
        let vel = [0.0, 5.0];
        let a0 = [0.0, 20.0];
        let f = contact_force(vel, a0, &[c]);
        let m = f64::from(BALL_MASS);
        let an = -(a0[1] + f[1] / m);
        let d = 0.95;
        let k = 1.0 / (d * d * 0.02 * 0.02);
        let aref = -(2.0 / (d * 0.02)) * (-5.0) - k * d * (-0.02 - CONTACT_MARGIN);
        assert!((an - (d * aref + (1.0 - d) * (-20.0))).abs() < 1e-9, "{an}");
        assert_eq!(f[0], 0.0);
    }

    #[test]
    fn separating_contact_pushes_nothing() {
        // Moving away fast: the reference acceleration is below the free one, no force.
        let c = Contact {
            dist: 0.003,
            normal: [1.0, 0.0],
        };
        assert_eq!(contact_force([5.0, 0.0], [10.0, 0.0], &[c]), [0.0, 0.0]);
    }

    #[test]
    fn finds_wall_cells_around_the_ball() {
        let m = Maze::builtin("four_rooms").unwrap();
        let w = WallCells::new(&m);
        let mut out = [Contact::default(); MAX_CONTACTS];
        // Cell (1,1) centre is 0.5 m from the walls: no contact.
        assert_eq!(w.contacts([-4.0, 4.0], &mut out), 0);
        // 0.01 m from the left wall (x = -4.5): beyond the 0.004 m margin, no contact.
        assert_eq!(w.contacts([-4.39, 4.0], &mut out), 0);
        // 0.002 m from it: one contact, normal pointing away from the wall.
        assert_eq!(w.contacts([-4.398, 4.0], &mut out), 1);
        assert!(
            (out[0].dist - 0.002).abs() < 1e-8 && out[0].normal[0] == 1.0,
            "{:?}",
            out[0]
        );
        // In the corner: two walls.
        assert_eq!(w.contacts([-4.399, 4.399], &mut out), 2);
        assert!((w.clearance([-4.39, 4.0]) - 0.11).abs() < 1e-12);
        assert_eq!(w.clearance([100.0, 0.0]), f64::INFINITY);
    }
}
