//! End-effector trajectory following (paper Section III-B, eq. 3, 8–11).
//!
//! Reference form, 3 rows: `J_e` is the position Jacobian of the tracked point
//! (default: the origin of the stack's tip link) and the reference is
//! `ẋ = −γ_e e + ẋ*` with `e = x_e − x*` (eq. 8). The path starts where the
//! end-effector is at the first cycle (S), visits the waypoints and, with
//! `return_to_start`, goes back to S. Each segment follows a cosine velocity
//! profile whose peak is `peak_velocity`; at its end the reference holds the
//! waypoint until `‖e‖ ≤ reach_tolerance`, then dwells `dwell` seconds and
//! starts the next segment. Reaching a waypoint raises `PS_FLAG_MILESTONE`;
//! reaching the last one raises `PS_FLAG_DONE` (kept from then on).

use priostack_sdk::abi::{PS_FLAG_DONE, PS_FLAG_MILESTONE};
use priostack_sdk::serde::Deserialize;
use priostack_sdk::{Context, Output, Setup, Shape, Task, TaskError, toml, validate};
use std::f64::consts::PI;

/// Waypoints: inline `[[x, y, z], ...]` or `"file.toml#key"` naming an array
/// (of `[x, y, z]` or of tables with a `position`) in another TOML file.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", untagged)]
pub enum Waypoints {
    /// Inline list.
    Inline(Vec<[f64; 3]>),
    /// Reference into a file, relative to the stack file.
    File(String),
}

/// `params` of a `trajectory` task.
#[derive(Debug, Clone, Deserialize)]
#[serde(crate = "priostack_sdk::serde", deny_unknown_fields)]
pub struct Params {
    /// γ_e, 1/s.
    pub gain: f64,
    /// Peak path speed, m/s.
    pub peak_velocity: f64,
    /// A waypoint is reached when ‖e‖ ≤ this, m.
    pub reach_tolerance: f64,
    /// Waypoints after the start.
    pub waypoints: Waypoints,
    /// Pause at each waypoint once reached, s.
    #[serde(default = "default_dwell")]
    pub dwell: f64,
    /// Go back to the start after the last waypoint.
    #[serde(default = "default_true")]
    pub return_to_start: bool,
    /// Tracked link (default: the stack's tip).
    #[serde(default)]
    pub link: Option<String>,
}

fn default_dwell() -> f64 {
    1.0
}
fn default_true() -> bool {
    true
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Moving along segment `k` (towards path[k + 1]), started at `t0`.
    Moving { t0: f64 },
    /// Holding path[k + 1] until reached.
    Holding,
    /// Reached, dwelling until `until`.
    Dwelling { until: f64 },
    /// Last waypoint reached.
    Done,
}

/// The trajectory task.
pub struct Trajectory {
    params: Params,
    link: usize,
    /// S, then the waypoints, then S again (with return_to_start).
    path: Vec<[f64; 3]>,
    segment: usize,
    phase: Phase,
    started: bool,
    jac: Vec<f64>,
}

fn load_waypoints(spec: &Waypoints, setup: &Setup) -> Result<Vec<[f64; 3]>, TaskError> {
    let (file, key) = match spec {
        Waypoints::Inline(v) => return Ok(v.clone()),
        Waypoints::File(s) => s.split_once('#').unwrap_or((s.as_str(), "waypoints")),
    };
    let path = setup.resolve(file);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| TaskError::msg(format!("waypoints: cannot read {}: {e}", path.display())))?;
    let doc: toml::Table = toml::from_str(&text)
        .map_err(|e| TaskError::msg(format!("waypoints: {}: {e}", path.display())))?;
    let mut value = toml::Value::Table(doc);
    for part in key.split('.') {
        value = value
            .as_table()
            .and_then(|t| t.get(part))
            .cloned()
            .ok_or_else(|| {
                TaskError::msg(format!("waypoints: {} has no key `{key}`", path.display()))
            })?;
    }
    let items = value.as_array().ok_or_else(|| {
        TaskError::msg(format!(
            "waypoints: `{key}` in {} is not an array",
            path.display()
        ))
    })?;
    let point = |v: &toml::Value| -> Option<[f64; 3]> {
        let arr = match v {
            toml::Value::Array(a) => a,
            toml::Value::Table(t) => t.get("position")?.as_array()?,
            _ => return None,
        };
        let f = |x: &toml::Value| x.as_float().or_else(|| x.as_integer().map(|i| i as f64));
        match arr.as_slice() {
            [x, y, z] => Some([f(x)?, f(y)?, f(z)?]),
            _ => None,
        }
    };
    items
        .iter()
        .enumerate()
        .map(|(i, v)| {
            point(v).ok_or_else(|| {
                TaskError::msg(format!("waypoints: entry {i} of `{key}` in {} is not [x, y, z] or {{ position = [x, y, z] }}", path.display()))
            })
        })
        .collect()
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl Trajectory {
    /// Reference position and velocity at time `t`.
    fn reference(&self, t: f64) -> ([f64; 3], [f64; 3]) {
        let target = self.path[(self.segment + 1).min(self.path.len() - 1)];
        let Phase::Moving { t0 } = self.phase else {
            return (target, [0.0; 3]);
        };
        let from = self.path[self.segment];
        let length = dist(&from, &target);
        if length < 1e-12 {
            return (target, [0.0; 3]);
        }
        // Cosine profile: s(τ) = L/2 (1 − cos(πτ/T)), peak speed πL/(2T).
        let duration = PI * length / (2.0 * self.params.peak_velocity);
        let tau = (t - t0).clamp(0.0, duration);
        let s = 0.5 * length * (1.0 - (PI * tau / duration).cos());
        let ds = 0.5 * length * (PI / duration) * (PI * tau / duration).sin();
        let mut x = [0.0; 3];
        let mut v = [0.0; 3];
        for k in 0..3 {
            let u = (target[k] - from[k]) / length;
            x[k] = from[k] + s * u;
            v[k] = ds * u;
        }
        (x, v)
    }

    fn segment_duration(&self) -> f64 {
        let from = self.path[self.segment];
        let to = self.path[(self.segment + 1).min(self.path.len() - 1)];
        PI * dist(&from, &to) / (2.0 * self.params.peak_velocity)
    }
}

impl Task for Trajectory {
    type Params = Params;

    fn new(params: Params, setup: &Setup) -> Result<Self, TaskError> {
        validate::positive("gain", params.gain)?;
        validate::positive("peak_velocity", params.peak_velocity)?;
        validate::positive("reach_tolerance", params.reach_tolerance)?;
        if !(params.dwell.is_finite() && params.dwell >= 0.0) {
            return Err(TaskError::msg(format!(
                "dwell must be finite and >= 0, got {}",
                params.dwell
            )));
        }
        let link = match &params.link {
            None => setup.tip_link,
            Some(name) => setup.link(name).ok_or_else(|| {
                TaskError::msg(format!(
                    "link `{name}` is not in the robot (links: {})",
                    setup.link_names.join(", ")
                ))
            })?,
        };
        let waypoints = load_waypoints(&params.waypoints, setup)?;
        if waypoints.is_empty() {
            return Err(TaskError::new("at least one waypoint is needed"));
        }
        if waypoints.iter().flatten().any(|x| !x.is_finite()) {
            return Err(TaskError::new("waypoints must be finite"));
        }
        let mut path = Vec::with_capacity(waypoints.len() + 2);
        path.push([0.0; 3]); // S, set at the first update
        path.extend(waypoints);
        if params.return_to_start {
            path.push([0.0; 3]);
        }
        Ok(Trajectory {
            params,
            link,
            path,
            segment: 0,
            phase: Phase::Holding,
            started: false,
            jac: vec![0.0; 3 * setup.dof],
        })
    }

    fn shape(&self) -> Shape {
        Shape::reference(3)
    }

    fn update(&mut self, ctx: &Context<'_>, out: &mut Output<'_>) -> Result<(), TaskError> {
        let t = ctx.time();
        let x_e = ctx
            .link_position(self.link)
            .ok_or(TaskError::new("tracked link has no frame"))?;
        if !self.started {
            self.path[0] = x_e;
            if self.params.return_to_start {
                let last = self.path.len() - 1;
                self.path[last] = x_e;
            }
            self.segment = 0;
            self.phase = Phase::Moving { t0: t };
            self.started = true;
        }
        let mut flags = 0;
        // Advance the phase machine with the current error.
        let (x_ref, _) = self.reference(t);
        let e_norm = dist(&x_e, &x_ref);
        match self.phase {
            Phase::Moving { t0 } if t - t0 >= self.segment_duration() => {
                self.phase = Phase::Holding
            }
            Phase::Holding if e_norm <= self.params.reach_tolerance => {
                flags |= PS_FLAG_MILESTONE;
                if self.segment + 2 >= self.path.len() {
                    self.phase = Phase::Done;
                } else {
                    self.phase = Phase::Dwelling {
                        until: t + self.params.dwell,
                    };
                }
            }
            Phase::Dwelling { until } if t >= until => {
                self.segment += 1;
                self.phase = Phase::Moving { t0: t };
            }
            _ => {}
        }
        if self.phase == Phase::Done {
            flags |= PS_FLAG_DONE;
        }
        let (x_ref, v_ref) = self.reference(t);
        ctx.point_jacobian(self.link, x_e, &mut self.jac)?;
        let n = ctx.dof();
        let mut e2 = 0.0;
        for r in 0..3 {
            out.jacobian_row(r)
                .copy_from_slice(&self.jac[r * n..(r + 1) * n]);
            let e = x_e[r] - x_ref[r];
            e2 += e * e;
            out.reference()[r] = -self.params.gain * e + v_ref[r];
            out.activation()[r] = 1.0;
        }
        out.set_rows(3);
        out.set_residual(e2.sqrt());
        out.set_phase((self.segment + 1) as u32);
        out.set_flags(flags);
        Ok(())
    }

    fn reset(&mut self) -> Result<(), TaskError> {
        self.started = false;
        self.segment = 0;
        self.phase = Phase::Holding;
        Ok(())
    }
}

priostack_sdk::export_task!(Trajectory, name = "trajectory");
