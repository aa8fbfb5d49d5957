//! The states a plugin is checked on: seeded random joint positions and
//! velocities within the limits, random contacts and obstacles, and the
//! context of one call built from them by the engine's own code
//! (`priostack_engine::host::call`).

use crate::Conformance;
use nalgebra::Vector3;
use priostack_abi::{PsBytes, PsContact, PsFrame, PsInput, PsObstacle, PsStr};
use priostack_engine::host::call::copy_frames;
use priostack_engine::robot::{Kinematics, RobotModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub(crate) struct RandomContact {
    pub(crate) link: u32,
    pub(crate) offset: Vector3<f64>,
    pub(crate) normal: Vector3<f64>,
    pub(crate) force: f64,
    pub(crate) taxels: u32,
}

pub(crate) struct RandomObstacle {
    pub(crate) link: u32,
    pub(crate) distance: Vector3<f64>,
    pub(crate) points: u32,
}

pub(crate) struct State {
    pub(crate) q: Vec<f64>,
    pub(crate) qd: Vec<f64>,
    pub(crate) contacts: Vec<RandomContact>,
    pub(crate) obstacles: Vec<RandomObstacle>,
}

/// Everything one call's context borrows, owned by the testkit and built
/// before allocations are counted.
pub(crate) struct CallState {
    pub(crate) q: Vec<f64>,
    pub(crate) qd: Vec<f64>,
    pub(crate) frames: Vec<PsFrame>,
    pub(crate) kin: Kinematics,
    pub(crate) contacts: Vec<PsContact>,
    pub(crate) obstacles: Vec<PsObstacle>,
    pub(crate) inputs: Vec<PsInput>,
    pub(crate) cycle: u64,
    pub(crate) refuse_jacobian: bool,
}

impl CallState {
    /// The context of cycle `cycle` for state `s`; `inputs` are the declared
    /// inputs, each served as empty raw bytes (the names outlive the state).
    pub(crate) fn new(model: &RobotModel, s: &State, cycle: u64, inputs: &[String]) -> CallState {
        let mut kin = Kinematics::new(model);
        kin.update(model, &s.q);
        let mut frames = vec![PsFrame::default(); model.link_names().len()];
        copy_frames(&kin, &mut frames);
        let contacts = s
            .contacts
            .iter()
            .map(|c| {
                let o = frames[c.link as usize].position;
                PsContact {
                    link: c.link,
                    taxels: c.taxels,
                    point: [o[0] + c.offset.x, o[1] + c.offset.y, o[2] + c.offset.z],
                    normal: [c.normal.x, c.normal.y, c.normal.z],
                    force: c.force,
                }
            })
            .collect();
        let obstacles = s
            .obstacles
            .iter()
            .map(|o| {
                let p = frames[o.link as usize].position;
                let d = o.distance;
                PsObstacle {
                    sensor_link: o.link,
                    sensor: 0,
                    centroid: [p[0] + d.x, p[1] + d.y, p[2] + d.z],
                    sensor_position: p,
                    distance: [d.x, d.y, d.z],
                    points: o.points,
                    reserved: 0,
                }
            })
            .collect();
        let inputs = inputs
            .iter()
            .map(|name| PsInput {
                name: PsStr::new(name),
                kind: priostack_abi::PS_INPUT_BYTES,
                fresh: 1,
                sequence: cycle,
                stamp_ns: cycle * 1_000_000,
                bytes: PsBytes {
                    ptr: std::ptr::null(),
                    len: 0,
                },
            })
            .collect();
        CallState {
            q: s.q.clone(),
            qd: s.qd.clone(),
            frames,
            kin,
            contacts,
            obstacles,
            inputs,
            cycle,
            refuse_jacobian: false,
        }
    }
}

impl Conformance {
    pub(crate) fn random_states(&self, model: &RobotModel) -> Vec<State> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let limits = model.limits();
        let n = model.dof();
        let links = model.link_names().len();
        (0..self.states)
            .map(|_| {
                let q: Vec<f64> = (0..n)
                    .map(|j| {
                        let lo = limits.q_min[j].max(-std::f64::consts::PI);
                        let hi = limits.q_max[j].min(std::f64::consts::PI);
                        rng.random_range(lo..=hi)
                    })
                    .collect();
                let qd: Vec<f64> = (0..n)
                    .map(|j| rng.random_range(-1.0..=1.0) * limits.qd_max[j])
                    .collect();
                let contacts = if self.contacts {
                    (0..rng.random_range(0..=4))
                        .map(|_| RandomContact {
                            link: rng.random_range(0..links) as u32,
                            offset: unit(&mut rng) * rng.random_range(0.0..0.1),
                            normal: unit(&mut rng),
                            force: rng.random_range(0.0..2000.0),
                            taxels: rng.random_range(1..20),
                        })
                        .collect()
                } else {
                    Vec::new()
                };
                let obstacles = if self.obstacles {
                    (0..rng.random_range(0..=3))
                        .map(|_| RandomObstacle {
                            link: rng.random_range(0..links) as u32,
                            distance: unit(&mut rng) * rng.random_range(0.02..0.5),
                            points: rng.random_range(1..64),
                        })
                        .collect()
                } else {
                    Vec::new()
                };
                State {
                    q,
                    qd,
                    contacts,
                    obstacles,
                }
            })
            .collect()
    }
}

pub(crate) fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let norm = v.norm();
        if norm > 0.1 && norm <= 1.0 {
            return v / norm;
        }
    }
}
