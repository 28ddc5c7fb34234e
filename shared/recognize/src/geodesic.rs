//! Exact shortest-path (geodesic) distances in a maze for a ball of a given radius.
//!
//! The walls, inflated by the clearance (Minkowski sum with a square), are axis-aligned rectangles;
//! a shortest path between two free points is a polyline through rectangle corners (a
//! visibility graph). Corners and their all-pairs distances are computed once per maze; a goal
//! costs one pass over the corners it sees; a query point costs one visibility test per corner
//! (shared by all goals) plus one per goal.

use gdgr_core::Maze;

/// Points closer than this to a rectangle face count as on it (metres).
const EPS: f32 = 1e-4;

#[derive(Debug, Clone, Copy)]
struct Rect {
    min: [f32; 2],
    max: [f32; 2],
}

impl Rect {
    /// Strictly inside the rectangle shrunk by EPS.
    fn contains(&self, p: [f32; 2]) -> bool {
        p[0] > self.min[0] + EPS
            && p[0] < self.max[0] - EPS
            && p[1] > self.min[1] + EPS
            && p[1] < self.max[1] - EPS
    }

    /// Whether the segment a-b crosses the rectangle's interior (shrunk by EPS): Liang-Barsky.
    fn cuts(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        let (mut t0, mut t1) = (0.0f32, 1.0f32);
        for k in 0..2 {
            let lo = self.min[k] + EPS;
            let hi = self.max[k] - EPS;
            let d = b[k] - a[k];
            if d.abs() < 1e-12 {
                if a[k] <= lo || a[k] >= hi {
                    return false;
                }
            } else {
                let (mut ta, mut tb) = ((lo - a[k]) / d, (hi - a[k]) / d);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
                if t0 >= t1 {
                    return false;
                }
            }
        }
        t0 < t1
    }

    /// The nearest point on the boundary from an inside point, and its distance.
    fn push_out(&self, p: [f32; 2]) -> ([f32; 2], f32) {
        let cands = [
            ([self.min[0], p[1]], p[0] - self.min[0]),
            ([self.max[0], p[1]], self.max[0] - p[0]),
            ([p[0], self.min[1]], p[1] - self.min[1]),
            ([p[0], self.max[1]], self.max[1] - p[1]),
        ];
        cands
            .into_iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("four candidates")
    }
}

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Geodesic distances in one maze for one clearance.
#[derive(Debug, Clone)]
pub struct Geodesic {
    rects: Vec<Rect>,
    nodes: Vec<[f32; 2]>,
    /// All-pairs shortest distances between nodes, row-major; `INFINITY` if disconnected.
    d: Vec<f32>,
}

/// Precomputed distances from every graph node to one goal.
#[derive(Debug, Clone)]
pub struct GoalField {
    goal: [f32; 2],
    /// The goal moved out of any inflated wall.
    free_goal: [f32; 2],
    /// Distance from the raw goal to its free projection.
    extra: f32,
    node_to_goal: Vec<f32>,
}

impl GoalField {
    /// The goal as given.
    pub fn goal(&self) -> [f32; 2] {
        self.goal
    }
}

impl Geodesic {
    /// The visibility graph of `maze` for a disc of radius `clearance` (metres, >= 0).
    pub fn new(maze: &Maze, clearance: f32) -> Self {
        let rects: Vec<Rect> = maze
            .wall_boxes()
            .iter()
            .map(|b| Rect {
                min: [
                    b.center[0] - b.half[0] - clearance,
                    b.center[1] - b.half[1] - clearance,
                ],
                max: [
                    b.center[0] + b.half[0] + clearance,
                    b.center[1] + b.half[1] + clearance,
                ],
            })
            .collect();
        let (lo, hi) = maze.bounds();
        let mut nodes: Vec<[f32; 2]> = Vec::new();
        for r in &rects {
            for p in [
                [r.min[0], r.min[1]],
                [r.min[0], r.max[1]],
                [r.max[0], r.min[1]],
                [r.max[0], r.max[1]],
            ] {
                let inside_map = p[0] > lo[0] && p[0] < hi[0] && p[1] > lo[1] && p[1] < hi[1];
                if inside_map
                    && !rects.iter().any(|q| q.contains(p))
                    && !nodes.iter().any(|n| dist(*n, p) < EPS)
                {
                    nodes.push(p);
                }
            }
        }
        let n = nodes.len();
        let mut d = vec![f32::INFINITY; n * n];
        for i in 0..n {
            d[i * n + i] = 0.0;
            for j in i + 1..n {
                if !rects.iter().any(|r| r.cuts(nodes[i], nodes[j])) {
                    let w = dist(nodes[i], nodes[j]);
                    d[i * n + j] = w;
                    d[j * n + i] = w;
                }
            }
        }
        for k in 0..n {
            for i in 0..n {
                let dik = d[i * n + k];
                if dik == f32::INFINITY {
                    continue;
                }
                for j in 0..n {
                    let v = dik + d[k * n + j];
                    if v < d[i * n + j] {
                        d[i * n + j] = v;
                    }
                }
            }
        }
        Self { rects, nodes, d }
    }

    /// Corners of the visibility graph.
    pub fn nodes(&self) -> &[[f32; 2]] {
        &self.nodes
    }

    fn visible(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        !self.rects.iter().any(|r| r.cuts(a, b))
    }

    /// Moves a point lying inside an inflated wall to the nearest free boundary point; returns it
    /// and the distance moved (0 for a free point).
    fn free_point(&self, p: [f32; 2]) -> ([f32; 2], f32) {
        let mut q = p;
        let mut moved = 0.0;
        for _ in 0..8 {
            let Some(r) = self.rects.iter().find(|r| r.contains(q)) else {
                break;
            };
            let (nq, d) = r.push_out(q);
            q = nq;
            moved += d;
        }
        (q, moved)
    }

    /// Precomputes the distances from every node to `goal`.
    pub fn goal_field(&self, goal: [f32; 2]) -> GoalField {
        let (g, extra) = self.free_point(goal);
        let n = self.nodes.len();
        let seen: Vec<(usize, f32)> = (0..n)
            .filter(|&m| self.visible(self.nodes[m], g))
            .map(|m| (m, dist(self.nodes[m], g)))
            .collect();
        let node_to_goal = (0..n)
            .map(|i| {
                seen.iter()
                    .map(|&(m, dm)| self.d[i * n + m] + dm)
                    .fold(f32::INFINITY, f32::min)
            })
            .collect();
        GoalField {
            goal,
            free_goal: g,
            extra,
            node_to_goal,
        }
    }

    /// Geodesic distance from `p` to each field's goal (`INFINITY` if unreachable).
    pub fn distances(&self, p: [f32; 2], fields: &[GoalField], out: &mut [f32]) {
        self.distances_and_directions(p, fields, out, None);
    }

    /// [`Geodesic::distances`], and with `dirs` the unit direction of the first leg of each
    /// shortest path (toward the goal or the first corner on the way; `[0, 0]` at the goal or
    /// where unreachable): the direction an optimal agent at `p` heads in. Same cost.
    pub fn distances_and_directions<F: std::borrow::Borrow<GoalField>>(
        &self,
        p: [f32; 2],
        fields: &[F],
        out: &mut [f32],
        mut dirs: Option<&mut [[f32; 2]]>,
    ) {
        let (q, extra) = self.free_point(p);
        // Nodes seen from q, found lazily: only when some goal is not in direct sight.
        let mut seen: Option<Vec<(usize, f32)>> = None;
        for (k, (f, o)) in fields.iter().zip(out.iter_mut()).enumerate() {
            let f: &GoalField = f.borrow();
            let g = f.free_goal;
            let direct = if self.visible(q, g) {
                dist(q, g)
            } else {
                f32::INFINITY
            };
            let (via, via_node) = if direct.is_finite() {
                (f32::INFINITY, None)
            } else {
                let s = seen.get_or_insert_with(|| {
                    (0..self.nodes.len())
                        .filter(|&m| self.visible(q, self.nodes[m]))
                        .map(|m| (m, dist(q, self.nodes[m])))
                        .collect()
                });
                s.iter()
                    .map(|&(m, dm)| (dm + f.node_to_goal[m], Some(m)))
                    .fold((f32::INFINITY, None), |a, b| if b.0 < a.0 { b } else { a })
            };
            *o = direct.min(via) + extra + f.extra;
            if let Some(d) = dirs.as_deref_mut() {
                let target = if direct.is_finite() {
                    Some(g)
                } else {
                    via_node.map(|m| self.nodes[m])
                };
                d[k] = match target {
                    Some(t) => {
                        let len = dist(q, t);
                        if len > EPS {
                            [(t[0] - q[0]) / len, (t[1] - q[1]) / len]
                        } else {
                            [0.0, 0.0]
                        }
                    }
                    None => [0.0, 0.0],
                };
            }
        }
    }

    /// Geodesic distance between two points.
    pub fn distance(&self, a: [f32; 2], b: [f32; 2]) -> f32 {
        let f = self.goal_field(b);
        let mut out = [0.0];
        self.distances(a, std::slice::from_ref(&f), &mut out);
        out[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_in_one_room_and_around_walls_between_rooms() {
        let m = Maze::builtin("four_rooms").unwrap();
        let g = Geodesic::new(&m, 0.1);
        // Same room: Euclidean.
        let a = m.cell_center(gdgr_core::Cell::new(1, 1));
        let b = m.cell_center(gdgr_core::Cell::new(4, 4));
        assert!((g.distance(a, b) - dist(a, b)).abs() < 1e-4);
        // (1,1) -> (7,3): through the doorway (5,2), just around its lower corner (0.6, 2.6).
        let c = m.cell_center(gdgr_core::Cell::new(7, 3));
        let d = g.distance(a, c);
        let corner = [0.6, 2.6];
        assert!(
            (d - (dist(a, corner) + dist(corner, c))).abs() < 1e-4,
            "{d}"
        );
        // (1,1) -> (7,7): two doorways, far longer than the straight line.
        let far = m.cell_center(gdgr_core::Cell::new(7, 7));
        let df = g.distance(a, far);
        assert!(df > dist(a, far) + 1.0 && df < 12.0 + 1e-3, "{df}");
        // Symmetric.
        assert!((g.distance(c, a) - d).abs() < 1e-4);
        // The door corner path: (1,1) -> doorway (5,2) -> (7,3) is an upper bound.
        let door = m.cell_center(gdgr_core::Cell::new(5, 2));
        assert!(d <= dist(a, door) + dist(door, c) + 1e-4);
        // Every free cell is reachable in four_rooms; distances obey the triangle inequality.
        let cells: Vec<_> = m.free_cells().iter().map(|c| m.cell_center(*c)).collect();
        for &p in cells.iter().step_by(7) {
            for &q in cells.iter().step_by(5) {
                let pq = g.distance(p, q);
                assert!(pq.is_finite() && pq + 1e-4 >= dist(p, q));
                assert!(pq <= g.distance(p, door) + g.distance(door, q) + 1e-3);
            }
        }
    }

    #[test]
    fn points_inside_an_inflated_wall_are_projected() {
        let m = Maze::builtin("four_rooms").unwrap();
        let g = Geodesic::new(&m, 0.1);
        // 0.05 m from the left outer wall (inside the 0.1 inflation).
        let p = [-4.45, 4.0];
        let q = [-4.0, 4.0];
        let d = g.distance(p, q);
        assert!((d - 0.45).abs() < 1e-3, "{d}");
    }
}
