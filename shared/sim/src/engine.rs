//! N balls in one rapier world, stepped together by one pipeline step.
//!
//! The balls never interact. With [`ContactModel::Mujoco`] (the default) the world holds only the
//! balls: each step the wall contact force is computed from MuJoCo's soft-contact law
//! ([`crate::contact`]) and applied with the actuator and damping forces, and rapier integrates.
//! With [`ContactModel::Rapier`] the walls are fixed rapier colliders and rapier's solver makes the
//! contact (kept to measure it against MuJoCo; it does not reach parity).

use gdgr_core::Maze;
use gdgr_core::consts::{
    ACTION_GEAR, ACTION_LIMIT, BALL_MASS, BALL_RADIUS, DT, JOINT_DAMPING, VELOCITY_LIMIT,
};
use rapier2d::prelude::*;

use crate::contact::{Contact, MAX_CONTACTS, WallCells, contact_force};
use crate::params::{
    CONTACT_MARGIN, RAPIER_CONTACT_DAMPING_RATIO, RAPIER_CONTACT_NATURAL_FREQUENCY,
    RAPIER_MAX_CORRECTIVE_VELOCITY, RAPIER_PREDICTION_DISTANCE,
};

/// How wall contacts are computed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ContactModel {
    /// MuJoCo's soft contact on per-cell wall boxes (margin, solref, solimp of `point.xml`),
    /// reproduced exactly and integrated by rapier: the parity model, and the default.
    #[default]
    Mujoco,
    /// rapier's own contact solver on fixed per-cell wall colliders, tuned to MuJoCo's contact
    /// (see `params.rs`). Kept for comparison only: its contacts differ from MuJoCo's and
    /// trajectories that graze walls diverge (see `docs/SIMULATOR.md`).
    Rapier,
}

const BALLS: Group = Group::GROUP_1;
const WALLS: Group = Group::GROUP_2;

pub(crate) struct Engine {
    world: PhysicsWorld,
    balls: Vec<RigidBodyHandle>,
    walls: WallCells,
    model: ContactModel,
}

impl Engine {
    pub fn new(maze: &Maze, n: usize, model: ContactModel) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        let p = &mut world.integration_parameters;
        p.dt = DT;
        // One substep: forces, contact and position update happen once per 0.01 s, as in MuJoCo's
        // Euler step (more substeps would integrate a different discrete system).
        p.num_solver_iterations = 1;
        p.num_internal_pgs_iterations = 1;
        // No continuous collision detection: MuJoCo has none, and its balls do sink into walls.
        p.max_ccd_substeps = 0;
        // Contacts must be recomputed from the current pose every step.
        p.contact_recycling = false;
        // Impulses are not carried over (a reset teleports a ball; MuJoCo solves from scratch).
        p.warmstart_coefficient = 0.0;
        p.normalized_max_linear_velocity = Real::MAX;
        if model == ContactModel::Rapier {
            let soft = SpringCoefficients::new(
                RAPIER_CONTACT_NATURAL_FREQUENCY,
                RAPIER_CONTACT_DAMPING_RATIO,
            );
            p.contact_softness = soft;
            p.static_contact_softness = soft;
            // No relax pass: it would zero the push-out velocity that MuJoCo keeps.
            p.num_internal_stabilization_iterations = 0;
            p.normalized_prediction_distance = RAPIER_PREDICTION_DISTANCE;
            p.normalized_max_corrective_velocity = RAPIER_MAX_CORRECTIVE_VELOCITY;
            for (x, y) in (0..maze.height()).flat_map(|y| (0..maze.width()).map(move |x| (x, y))) {
                let cell = gdgr_core::Cell::new(x, y);
                if maze.is_wall(cell) {
                    let c = maze.cell_center(cell);
                    let h = gdgr_core::consts::WALL_HALF_EXTENT;
                    world.colliders.insert(
                        ColliderBuilder::cuboid(h, h)
                            .translation(Vector::new(c[0], c[1]))
                            .friction(0.0)
                            .friction_combine_rule(CoefficientCombineRule::Min)
                            .restitution(0.0)
                            .restitution_combine_rule(CoefficientCombineRule::Min)
                            .collision_groups(InteractionGroups::new(
                                WALLS,
                                BALLS,
                                InteractionTestMode::And,
                            ))
                            .build(),
                    );
                }
            }
        }
        let mut engine = Self {
            world,
            balls: Vec::with_capacity(n),
            walls: WallCells::new(maze),
            model,
        };
        for _ in 0..n {
            engine.add_ball();
        }
        engine
    }

    fn add_ball(&mut self) {
        let body = RigidBodyBuilder::dynamic()
            .lock_rotations()
            .can_sleep(false)
            .ccd_enabled(false)
            .gravity_scale(0.0)
            .build();
        let h = match self.model {
            ContactModel::Mujoco => {
                let mut body = body;
                body.set_additional_mass_properties(
                    MassProperties::new(Vector::ZERO, BALL_MASS, 0.0),
                    false,
                );
                self.world.bodies.insert(body)
            }
            ContactModel::Rapier => {
                let h = self.world.bodies.insert(body);
                let collider = ColliderBuilder::ball(BALL_RADIUS)
                    .mass(BALL_MASS)
                    .friction(0.0)
                    .friction_combine_rule(CoefficientCombineRule::Min)
                    .restitution(0.0)
                    .restitution_combine_rule(CoefficientCombineRule::Min)
                    // MuJoCo's margin: contact starts 0.004 m before the surfaces touch and pushes
                    // towards that stand-off.
                    .contact_skin(CONTACT_MARGIN as f32)
                    .collision_groups(InteractionGroups::new(
                        BALLS,
                        WALLS,
                        InteractionTestMode::And,
                    ))
                    .build();
                self.world
                    .colliders
                    .insert_with_parent(collider, h, &mut self.world.bodies);
                h
            }
        };
        self.balls.push(h);
    }

    pub fn set_state(&mut self, i: usize, pos: [f32; 2], vel: [f32; 2]) {
        let rb = &mut self.world.bodies[self.balls[i]];
        rb.set_translation(Vector::new(pos[0], pos[1]), true);
        rb.set_linvel(Vector::new(vel[0], vel[1]), true);
        rb.reset_forces(true);
    }

    pub fn state(&self, i: usize) -> [f32; 4] {
        let rb = &self.world.bodies[self.balls[i]];
        let (p, v) = (rb.translation(), rb.linvel());
        [p.x, p.y, v.x, v.y]
    }

    pub fn position(&self, i: usize) -> [f32; 2] {
        let p = self.world.bodies[self.balls[i]].translation();
        [p.x, p.y]
    }

    /// Distance from ball `i`'s centre to the nearest wall surface (infinite if none is near).
    pub fn clearance(&self, i: usize) -> f32 {
        let p = self.position(i);
        self.walls.clearance([f64::from(p[0]), f64::from(p[1])]) as f32
    }

    pub fn clearance_at(&self, p: [f32; 2]) -> f32 {
        self.walls.clearance([f64::from(p[0]), f64::from(p[1])]) as f32
    }

    /// One 0.01 s step of every ball; `actions[i]` must be finite (checked by the caller), it is
    /// clipped here, as is each velocity component before the step.
    pub fn step(&mut self, actions: &[[f32; 2]]) {
        debug_assert_eq!(actions.len(), self.balls.len());
        let m = f64::from(BALL_MASS);
        let b = f64::from(JOINT_DAMPING);
        let h = f64::from(DT);
        // MuJoCo's Euler integrates damping implicitly: v' = v + h (F - b v + f_c) / (m + h b).
        // rapier integrates v' = v + h F_eff / m, x' = x + h v', so F_eff = (F - b v + f_c) / (1 + h b / m).
        // (rapier's own linear damping is applied after the position update: not MuJoCo's scheme.)
        let implicit = 1.0 / (1.0 + h * b / m);
        let mut contacts = [Contact::default(); MAX_CONTACTS];
        for (&handle, a) in self.balls.iter().zip(actions) {
            let rb = &mut self.world.bodies[handle];
            let p = rb.translation();
            let v = rb.linvel();
            let v = Vector::new(
                v.x.clamp(-VELOCITY_LIMIT, VELOCITY_LIMIT),
                v.y.clamp(-VELOCITY_LIMIT, VELOCITY_LIMIT),
            );
            let f = [
                f64::from(ACTION_GEAR * a[0].clamp(-ACTION_LIMIT, ACTION_LIMIT)),
                f64::from(ACTION_GEAR * a[1].clamp(-ACTION_LIMIT, ACTION_LIMIT)),
            ];
            let vd = [f64::from(v.x), f64::from(v.y)];
            let smooth = [f[0] - b * vd[0], f[1] - b * vd[1]];
            let fc = match self.model {
                ContactModel::Mujoco => {
                    let n = self
                        .walls
                        .contacts([f64::from(p.x), f64::from(p.y)], &mut contacts);
                    contact_force(vd, [smooth[0] / m, smooth[1] / m], &contacts[..n])
                }
                ContactModel::Rapier => [0.0; 2],
            };
            let force = Vector::new(
                ((smooth[0] + fc[0]) * implicit) as f32,
                ((smooth[1] + fc[1]) * implicit) as f32,
            );
            rb.set_linvel(v, false);
            rb.reset_forces(false);
            rb.add_force(force, true);
        }
        self.world.step();
    }
}
