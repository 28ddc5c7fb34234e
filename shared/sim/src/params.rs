//! Simulator-tuning constants: how MuJoCo's wall contact is reproduced, and the settings of the
//! rapier contact solver kept for comparison. Physical constants of the domain live in
//! [`gdgr_core::consts`]; see `docs/SIMULATOR.md` for how each value below was chosen and measured.

/// MuJoCo `geom margin` of `point.xml` (default class), metres, on the ball and on every wall box.
pub const GEOM_MARGIN: f64 = 0.002;
/// Contact margin of a ball-wall pair, metres. MuJoCo (3.x/4.x, `getMargin`) adds the margins of
/// the two geoms, so a contact exists, and pushes, while the surfaces are closer than 0.004 m.
/// Fitted to the parity data: with 0.002 the replay misses by centimetres, with 0.004 it agrees to 1e-7.
pub const CONTACT_MARGIN: f64 = 2.0 * GEOM_MARGIN;
/// MuJoCo default `solref[0]`, the contact time constant, seconds (raised to 2*DT if smaller:
/// MuJoCo's "refsafe"; 0.02 = 2 * 0.01 here, so unchanged).
pub const SOLREF_TIMECONST: f64 = 0.02;
/// MuJoCo default `solref[1]`, the contact damping ratio.
pub const SOLREF_DAMPRATIO: f64 = 1.0;
/// MuJoCo default `solimp`: impedance d0 at zero penetration, d_width at full, width (m), midpoint,
/// power. The impedance d in (0,1) blends the reference acceleration with the free one.
pub const SOLIMP: [f64; 5] = [0.9, 0.95, 0.001, 0.5, 2.0];
/// MuJoCo's `mjMINVAL`: the floor of regularisers and the "centre inside the box" test, metres.
pub const MJ_MINVAL: f64 = 1e-15;

/// Rapier-solver comparison model ([`crate::ContactModel::Rapier`]): natural frequency (Hz) of the
/// soft contact against fixed walls. With one substep at DT and the damping ratio below, rapier's
/// biased pass corrects erp = 0.24 of the penetration per step (MuJoCo's push-out rate is
/// h*d*K*imp = 0.25) and is nearly rigid in velocity (cfm factor 1 - 6e-5; MuJoCo keeps 0.2% of the
/// approach velocity). Best of a sweep (30-1000 Hz, damping ratio 2-100, relax pass on/off, skin
/// 0-0.005 m, prediction 0-0.02 m): mean replay error 0.045 m, against 0.02 m required.
pub const RAPIER_CONTACT_NATURAL_FREQUENCY: f32 = 1000.0;
/// Rapier-solver comparison model: damping ratio of the soft contact (see above).
pub const RAPIER_CONTACT_DAMPING_RATIO: f32 = 100.0;
/// Rapier-solver comparison model: speculative-contact distance, metres. Zero: like MuJoCo, no
/// contact before the surfaces are within the margin (the margin is the ball's contact skin).
pub const RAPIER_PREDICTION_DISTANCE: f32 = 0.0;
/// Rapier-solver comparison model: cap on the penetration-recovery velocity, m/s (MuJoCo has none;
/// large enough never to bind: 25/s * 0.05 m = 1.25 m/s).
pub const RAPIER_MAX_CORRECTIVE_VELOCITY: f32 = 100.0;
