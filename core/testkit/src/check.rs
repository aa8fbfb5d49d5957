//! The checks of [`Conformance::run`], one function each, in the order of
//! the crate documentation. Every call into the plugin goes through the
//! engine's own host code (`priostack_engine::host`): loader, instance,
//! context, Jacobian service, guarded output buffers and output check.

use crate::states::{CallState, State};
use crate::{Conformance, ConformanceError, Report, alloc};
use priostack_abi::{PS_ERR_PANIC, PS_OK, PsContact, PsObstacle, PsStatus, PsTaskOutput};
use priostack_engine::host::call::{CallContext, JacobianService, OutputBuffers, OutputFault};
use priostack_engine::host::{CreateArgs, Form, Plugin, TaskInstance};
use priostack_engine::robot::RobotModel;
use std::sync::Arc;

/// One instance with its buffers and the last call's output and message.
struct Probe {
    inst: TaskInstance,
    bufs: OutputBuffers,
    out: PsTaskOutput,
    message: String,
}

impl Probe {
    fn new(inst: TaskInstance, dof: usize) -> Probe {
        let mut bufs = OutputBuffers::new(inst.max_rows(), dof);
        let out = bufs.output();
        Probe {
            inst,
            bufs,
            out,
            message: String::with_capacity(1024),
        }
    }

    /// One update on `call`, allocation-free on the testkit's side.
    fn update(&mut self, model: &RobotModel, call: &CallState) -> PsStatus {
        let jacobian = if call.refuse_jacobian {
            JacobianService::refusing(model, &call.kin)
        } else {
            JacobianService::new(model, &call.kin)
        };
        let ctx = CallContext {
            time: call.cycle as f64 * 0.001,
            dt: 0.001,
            cycle: call.cycle,
            q: &call.q,
            qd: &call.qd,
            frames: &call.frames,
            jacobian: &jacobian,
            contacts: &call.contacts,
            obstacles: &call.obstacles,
            inputs: &call.inputs,
        }
        .to_abi();
        self.out = self.bufs.output();
        self.message.clear();
        match self.inst.update(&ctx, &mut self.out) {
            Ok(()) => PS_OK,
            Err(e) => {
                // Capacity 1024 ≥ the host's message buffer: no allocation.
                self.message.push_str(e.message);
                e.status
            }
        }
    }

    fn rows(&self) -> usize {
        self.out.rows as usize
    }

    fn fingerprint(&self) -> Vec<u64> {
        self.bufs.fingerprint(&self.out)
    }

    /// An update on a valid state must succeed with a valid output.
    fn valid_update(
        &mut self,
        model: &RobotModel,
        call: &CallState,
        label: &str,
        state: usize,
    ) -> Result<usize, ConformanceError> {
        let status = self.update(model, call);
        if status != PS_OK {
            return Err(ConformanceError::NotFinite(format!(
                "a valid random state (cycle {}) gave status {status}: {}",
                call.cycle, self.message
            )));
        }
        self.check_valid(label, state)?;
        Ok(self.rows())
    }

    /// The engine's output check, reported with the offending entry.
    fn check_valid(&self, label: &str, state: usize) -> Result<(), ConformanceError> {
        let (m, r) = (self.bufs.max_rows(), self.rows());
        let at = format!("instance {label}, state {state}");
        let form = self.inst.form();
        match self.bufs.check(&self.out, form) {
            Ok(_) => {}
            Err(OutputFault::Overflow) => {
                return Err(ConformanceError::Dimensions(format!(
                    "{at}: the plugin wrote past the host buffers"
                )));
            }
            Err(OutputFault::TooManyRows) => {
                return Err(ConformanceError::Dimensions(format!(
                    "{at}: rows = {r} > max_rows = {m}"
                )));
            }
            Err(OutputFault::BadActivation) => {
                let (i, v) = first_bad(self.bufs.activation(r), |a| (0.0..=1.0).contains(&a));
                return Err(ConformanceError::Dimensions(format!(
                    "{at}: activation[{i}] = {v} is outside [0, 1]"
                )));
            }
            Err(OutputFault::NonFiniteJacobian) => {
                let (i, v) = first_bad(self.bufs.jacobian(r), f64::is_finite);
                return Err(ConformanceError::NotFinite(format!(
                    "{at}: jacobian[{i}] = {v}"
                )));
            }
            Err(OutputFault::NonFiniteReference) => {
                let (what, values) = match form {
                    Form::Gradient => ("gradient", self.bufs.gradient()),
                    Form::Reference => ("reference", self.bufs.reference(r)),
                };
                let (i, v) = first_bad(values, f64::is_finite);
                return Err(ConformanceError::NotFinite(format!(
                    "{at}: {what}[{i}] = {v}"
                )));
            }
        }
        // The residual is for monitoring only; ±∞ is a legitimate "nothing
        // there" (the obstacle task's closest distance without obstacles).
        if self.out.residual.is_nan() {
            return Err(ConformanceError::NotFinite(format!(
                "{at}: residual[0] = {}",
                self.out.residual
            )));
        }
        Ok(())
    }
}

fn first_bad(values: &[f64], ok: impl Fn(f64) -> bool) -> (usize, f64) {
    values
        .iter()
        .copied()
        .enumerate()
        .find(|&(_, v)| !ok(v))
        .unwrap_or((0, f64::NAN))
}

impl Conformance {
    /// Run every check; the first failure is returned.
    pub fn run(&self) -> Result<Report, ConformanceError> {
        let model = self.robot.model()?;
        let plugin = handshake(&self.library)?;
        let stack_text = self.stack_text();
        let params = task_params(&stack_text)?;
        let create = || self.create(&plugin, &model, &stack_text, params.as_ref());

        // The counter must see the plugin's own allocations (its instance).
        let (first, create_allocs) = alloc::counted(create);
        let first = first?;
        let can_count = alloc::SUPPORTED && alloc::interposed() && create_allocs > 0;
        if alloc::SUPPORTED && self.require_alloc_check && !can_count {
            return Err(ConformanceError::Allocation(format!(
                "the counting allocator does not see the plugin's allocations \
                 (create made {create_allocs} counted allocations); is the test \
                 binary linked with priostack-testkit?"
            )));
        }
        let (m, n) = (first.max_rows(), model.dof());
        if m == 0 || m > 100_000 {
            return Err(ConformanceError::Dimensions(format!(
                "max_rows = {m}; a task needs 1..=100000 rows"
            )));
        }
        let gradient = first.form() == Form::Gradient;
        let states = self.random_states(&model);
        let mut a = Probe::new(first, n);
        let mut b = Probe::new(create()?, n);
        let (max_rows_used, mut updates, first_run) =
            self.lockstep(&model, &states, &mut a, &mut b)?;
        updates += self.after_reset(&model, &states, &mut a, &first_run)?;
        let alloc_counted_updates = if can_count {
            self.allocations(&model, &states, &mut a)?
        } else {
            0
        };
        let hostile = self.hostile(&model, &states, &create)?;
        drop((a, b));
        Ok(Report {
            name: plugin.name().to_owned(),
            version: plugin.version().to_owned(),
            max_rows: m,
            gradient_form: gradient,
            updates,
            max_rows_used,
            hostile,
            alloc_counted_updates,
        })
    }

    fn create(
        &self,
        plugin: &Arc<Plugin>,
        model: &RobotModel,
        stack_text: &str,
        params: Option<&toml::Value>,
    ) -> Result<TaskInstance, ConformanceError> {
        TaskInstance::create(
            plugin.clone(),
            &CreateArgs {
                robot: model,
                rate_hz: 1000.0,
                task_name: "conformance",
                stack_path: &self.stack_path,
                stack_text,
                task_index: 0,
                inputs: &self.uses,
                params,
            },
        )
        .map_err(|e| ConformanceError::Create(e.to_string()))
    }

    /// 2, 3, 5: two instances in lock step on the same random states must
    /// agree bit for bit; returns the rows used, the updates and the first
    /// half's fingerprints of `a`.
    fn lockstep(
        &self,
        model: &RobotModel,
        states: &[State],
        a: &mut Probe,
        b: &mut Probe,
    ) -> Result<(usize, usize, Vec<Vec<u64>>), ConformanceError> {
        let half = states.len() / 2;
        let (mut max_rows_used, mut updates) = (0, 0);
        let mut first_run = Vec::with_capacity(half);
        for (i, s) in states.iter().enumerate() {
            let call = CallState::new(model, s, i as u64, &self.uses);
            for (probe, label) in [(&mut *a, "a"), (&mut *b, "b")] {
                max_rows_used = max_rows_used.max(probe.valid_update(model, &call, label, i)?);
                updates += 1;
            }
            if a.fingerprint() != b.fingerprint() {
                return Err(ConformanceError::Lifecycle(format!(
                    "two instances fed the same states differ at state {i}: \
                     the plugin keeps state outside its instance"
                )));
            }
            if i < half {
                first_run.push(a.fingerprint());
            }
        }
        Ok((max_rows_used, updates, first_run))
    }

    /// After `reset`, `a` must repeat what a fresh instance did.
    fn after_reset(
        &self,
        model: &RobotModel,
        states: &[State],
        a: &mut Probe,
        first_run: &[Vec<u64>],
    ) -> Result<usize, ConformanceError> {
        a.inst
            .reset()
            .map_err(|e| ConformanceError::Lifecycle(format!("reset failed: {}", e.message)))?;
        for (i, s) in states.iter().take(first_run.len()).enumerate() {
            let call = CallState::new(model, s, i as u64, &self.uses);
            a.valid_update(model, &call, "a after reset", i)?;
            if self.reset_restores && a.fingerprint() != first_run[i] {
                return Err(ConformanceError::Lifecycle(format!(
                    "after reset, state {i} gives other outputs than a fresh instance did"
                )));
            }
        }
        Ok(first_run.len())
    }

    /// 6: no allocation over a second pass (everything warmed up).
    fn allocations(
        &self,
        model: &RobotModel,
        states: &[State],
        a: &mut Probe,
    ) -> Result<usize, ConformanceError> {
        let half = states.len() / 2;
        let (mut allocs, mut counted) = (0, 0);
        for (i, s) in states.iter().enumerate() {
            let call = CallState::new(model, s, (half + i) as u64, &self.uses);
            let (status, k) = alloc::counted(|| a.update(model, &call));
            allocs += k;
            if status != PS_OK {
                return Err(ConformanceError::NotFinite(format!(
                    "state {i}: update returned status {status}: {}",
                    a.message
                )));
            }
            counted += 1;
        }
        if allocs > 0 {
            return Err(ConformanceError::Allocation(format!(
                "{allocs} heap allocations in {counted} updates"
            )));
        }
        Ok(counted)
    }

    /// 4: hostile states, each on a fresh instance: contained, explained,
    /// and a panic poisons the instance until `reset`. Returns (tried,
    /// refused with an error status).
    fn hostile(
        &self,
        model: &RobotModel,
        states: &[State],
        create: &dyn Fn() -> Result<TaskInstance, ConformanceError>,
    ) -> Result<(usize, usize), ConformanceError> {
        let n = model.dof();
        let mut hostile = (0, 0);
        for h in Hostile::ALL {
            let mut probe = Probe::new(create()?, n);
            let mut call = CallState::new(model, &states[0], 0, &self.uses);
            h.apply(&mut call);
            let status = probe.update(model, &call);
            hostile.0 += 1;
            let fail = |what: String| {
                Err(ConformanceError::Containment(format!(
                    "{}: {what}",
                    h.name()
                )))
            };
            if !probe.bufs.guards_intact() {
                return fail("the plugin wrote past the host buffers".into());
            }
            if status == PS_OK {
                if probe.rows() > probe.bufs.max_rows() {
                    return fail(format!(
                        "rows = {} > max_rows = {}",
                        probe.rows(),
                        probe.bufs.max_rows()
                    ));
                }
                continue;
            }
            hostile.1 += 1;
            if probe.message.is_empty() {
                return fail(format!("status {status} without a message"));
            }
            if status == PS_ERR_PANIC {
                // Poisoned until reset, then usable again.
                let ok = CallState::new(model, &states[1], 1, &self.uses);
                if probe.update(model, &ok) == PS_OK {
                    return fail(
                        "the instance panicked but the next update succeeded (not poisoned)".into(),
                    );
                }
                if probe.inst.reset().is_err() {
                    return fail("reset after a panic failed".into());
                }
                let ok = CallState::new(model, &states[1], 2, &self.uses);
                let st = probe.update(model, &ok);
                if st != PS_OK {
                    return fail(format!(
                        "after a panic and reset, a valid state gives status {st}: {}",
                        probe.message
                    ));
                }
            }
        }
        Ok(hostile)
    }
}

/// 1: the library loads through the real loader and names itself properly.
fn handshake(library: &std::path::Path) -> Result<Arc<Plugin>, ConformanceError> {
    let plugin = Plugin::load(library)?;
    if plugin.name().is_empty() {
        return Err(ConformanceError::Table("empty plugin name".into()));
    }
    let v: Vec<&str> = plugin.version().split(['-', '+']).collect();
    let nums: Vec<&str> = v[0].split('.').collect();
    if nums.len() != 3 || nums.iter().any(|n| n.parse::<u64>().is_err()) {
        return Err(ConformanceError::Table(format!(
            "version `{}` is not semver x.y.z",
            plugin.version()
        )));
    }
    Ok(plugin)
}

/// The `params` table of the one task of `stack_text`.
fn task_params(stack_text: &str) -> Result<Option<toml::Value>, ConformanceError> {
    let doc: toml::Table = stack_text
        .parse()
        .map_err(|e| ConformanceError::Create(format!("params are not valid TOML: {e}")))?;
    Ok(doc
        .get("task")
        .and_then(|t| t.as_array())
        .and_then(|a| a.first())
        .and_then(|t| t.get("params"))
        .cloned())
}

/// Hostile inputs the plugin must survive.
#[derive(Clone, Copy, Debug)]
enum Hostile {
    NanJoints,
    HugeJoints,
    BadContactLink,
    NanContact,
    BadObstacleLink,
    JacobianRefused,
}

impl Hostile {
    const ALL: [Hostile; 6] = [
        Hostile::NanJoints,
        Hostile::HugeJoints,
        Hostile::BadContactLink,
        Hostile::NanContact,
        Hostile::BadObstacleLink,
        Hostile::JacobianRefused,
    ];

    fn name(self) -> &'static str {
        match self {
            Hostile::NanJoints => "NaN joint positions",
            Hostile::HugeJoints => "joint positions of 1e6 rad",
            Hostile::BadContactLink => "a contact on link index 9999",
            Hostile::NanContact => "a contact with NaN point and force",
            Hostile::BadObstacleLink => "an obstacle on link index 9999",
            Hostile::JacobianRefused => "a Jacobian service that refuses every request",
        }
    }

    fn apply(self, s: &mut CallState) {
        let contact = PsContact {
            link: 1,
            taxels: 3,
            point: [0.3, 0.0, 0.5],
            normal: [0.0, 0.0, 1.0],
            force: 900.0,
        };
        let obstacle = PsObstacle {
            sensor_link: 1,
            sensor: 0,
            centroid: [0.3, 0.1, 0.5],
            sensor_position: [0.3, 0.0, 0.5],
            distance: [0.0, 0.1, 0.0],
            points: 10,
            reserved: 0,
        };
        match self {
            Hostile::NanJoints => s.q.fill(f64::NAN),
            Hostile::HugeJoints => s.q.fill(1e6),
            Hostile::BadContactLink => {
                s.contacts = vec![PsContact {
                    link: 9999,
                    ..contact
                }]
            }
            Hostile::NanContact => {
                s.contacts = vec![PsContact {
                    point: [f64::NAN; 3],
                    force: f64::NAN,
                    ..contact
                }]
            }
            Hostile::BadObstacleLink => {
                s.obstacles = vec![PsObstacle {
                    sensor_link: 9999,
                    ..obstacle
                }]
            }
            Hostile::JacobianRefused => {
                s.contacts = vec![contact];
                s.obstacles = vec![obstacle];
                s.refuse_jacobian = true;
            }
        }
    }
}
