//! The inputs' side of a cycle: each input's latest sample is checked
//! (order, stamp, freshness) and, when new, turned into contacts or
//! obstacles by its perception.

use super::{Fault, Runtime, SampleFault};
use crate::config::{InputKind, OnStale};
use crate::io::{InputSample, SampleData};
use crate::perception::{ContactExtractor, ObstacleExtractor, TactileFrameRef, TofFrameRef};
use crate::robot::{Body, Kinematics};
use priostack_abi::{PsContact, PsObstacle};

// One per input, built once and never moved on the hot path: boxing the
// extractors would only add an indirection.
#[allow(clippy::large_enum_variant)]
pub(super) enum Perception {
    None,
    Skin {
        extractor: ContactExtractor,
        contacts: Vec<PsContact>,
    },
    Tof {
        extractor: ObstacleExtractor,
        obstacles: Vec<PsObstacle>,
    },
}

pub(super) struct InputState {
    pub(super) name: String,
    pub(super) kind: InputKind,
    pub(super) max_age: f64,
    pub(super) on_stale: OnStale,
    pub(super) last_sequence: Option<u64>,
    /// Last refused sequence, so a refused sample offered every cycle is counted once.
    pub(super) last_refused: Option<u64>,
    pub(super) last_stamp: f64,
    pub(super) stale: bool,
    pub(super) perception: Perception,
}

impl InputState {
    /// Why a new sample `s` is refused before its content is looked at:
    /// out of order, or a stamp that is not finite, older than the last
    /// accepted one, in the future of controller time `time`, or already
    /// older than `max_age`.
    fn order_or_stamp_fault(&self, s: &InputSample<'_>, time: f64) -> Option<SampleFault> {
        if self.last_sequence.is_some_and(|last| s.sequence < last) {
            Some(SampleFault::OutOfOrder)
        } else if !s.stamp.is_finite()
            || s.stamp < self.last_stamp
            || s.stamp > time + 1e-9
            || time - s.stamp > self.max_age
        {
            Some(SampleFault::BadStamp)
        } else {
            None
        }
    }
}

impl Runtime {
    /// Whether input `input`'s sample `s` would be refused at controller
    /// time `time` for its order or stamp (the check [`Runtime::step`]
    /// applies; a sample it has already accepted is not refused). The
    /// control loop asks before it takes the joint positions of a joint
    /// state, so that a refused state's `q` never reaches kinematics or a
    /// task. Allocation-free.
    pub fn refuses_sample(&self, input: usize, s: &InputSample<'_>, time: f64) -> bool {
        self.inputs.get(input).is_some_and(|i| {
            i.last_sequence != Some(s.sequence) && i.order_or_stamp_fault(s, time).is_some()
        })
    }

    pub(super) fn update_inputs(
        &mut self,
        time: f64,
        start: f64,
        samples: &[Option<InputSample<'_>>],
    ) {
        let mut any_stale = false;
        let mut stop = None;
        for (i, (input, sample)) in self.inputs.iter_mut().zip(samples).enumerate() {
            // A transport offers its latest sample every cycle until a newer
            // one arrives: act on each sequence once, count each refusal once.
            if let Some(s) = sample
                && input.last_sequence != Some(s.sequence)
                && input.last_refused != Some(s.sequence)
            {
                let refused = input.order_or_stamp_fault(s, time).or_else(|| {
                    process_sample(&mut input.perception, input.kind, s, &self.kin, &self.body)
                        .err()
                });
                match refused {
                    None => {
                        input.last_sequence = Some(s.sequence);
                        input.last_stamp = s.stamp;
                    }
                    Some(why) => {
                        // The input's age stays that of the last accepted sample.
                        input.last_refused = Some(s.sequence);
                        self.faults.rejected_samples += 1;
                        self.last_fault = Some(Fault::RejectedSample { input: i, why });
                    }
                }
            }
            let age = if input.last_sequence.is_some() {
                time - input.last_stamp
            } else {
                f64::INFINITY
            };
            // Before the first sample, give the input max_age from the start.
            let stale = if input.last_sequence.is_some() {
                age > input.max_age
            } else {
                time - start > input.max_age
            };
            input.stale = stale;
            if stale {
                any_stale = true;
                self.last_fault = Some(Fault::StaleInput { input: i, age });
                if input.on_stale == OnStale::Stop {
                    stop.get_or_insert(Fault::StaleInput { input: i, age });
                }
            }
        }
        if any_stale {
            self.faults.stale_cycles += 1;
        }
        if let Some(f) = stop {
            self.begin_stop(f);
        }
    }
}

pub(super) fn input_kind_code(kind: InputKind) -> u32 {
    match kind {
        InputKind::Tactile => priostack_abi::PS_INPUT_TACTILE,
        InputKind::Tof => priostack_abi::PS_INPUT_TOF,
        InputKind::JointState | InputKind::Bytes => priostack_abi::PS_INPUT_BYTES,
    }
}

pub(super) fn sample_bytes<'a>(data: &SampleData<'a>) -> &'a [u8] {
    match *data {
        // SAFETY: any initialised u16 slice is a valid byte slice of twice the
        // length with alignment 1.
        SampleData::Tactile(raw) => unsafe {
            std::slice::from_raw_parts(raw.as_ptr().cast::<u8>(), std::mem::size_of_val(raw))
        },
        // The distances are the payload a task would want; status goes via perception.
        SampleData::Tof { distance_mm, .. } => {
            // SAFETY: as above.
            unsafe {
                std::slice::from_raw_parts(
                    distance_mm.as_ptr().cast::<u8>(),
                    std::mem::size_of_val(distance_mm),
                )
            }
        }
        SampleData::Bytes(b) => b,
    }
}

fn process_sample(
    perception: &mut Perception,
    kind: InputKind,
    sample: &InputSample<'_>,
    kin: &Kinematics,
    body: &Body,
) -> Result<(), SampleFault> {
    match (perception, sample.data) {
        (
            Perception::Skin {
                extractor,
                contacts,
            },
            SampleData::Tactile(raw),
        ) => extractor
            .process(TactileFrameRef { raw }, kin.frames(), contacts)
            .map(|_| ())
            .map_err(|_| SampleFault::Malformed),
        (
            Perception::Tof {
                extractor,
                obstacles,
            },
            SampleData::Tof {
                distance_mm,
                status,
            },
        ) => extractor
            .process(
                TofFrameRef {
                    distance_mm,
                    status,
                },
                kin.frames(),
                body,
                obstacles,
            )
            .map(|_| ())
            .map_err(|_| SampleFault::Malformed),
        (Perception::None, SampleData::Bytes(_))
            if matches!(kind, InputKind::Bytes | InputKind::JointState) =>
        {
            Ok(())
        }
        _ => Err(SampleFault::Malformed),
    }
}
