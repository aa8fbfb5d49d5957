//! The stack file exactly as written: serde structs with spans, before any
//! path resolution or semantic check. `deny_unknown_fields` everywhere so that a
//! misspelt key is an error, not a silently ignored setting.

use std::collections::BTreeMap;

use serde::Deserialize;
use toml::Spanned;

use super::{InputKind, Isolation, OnError, OnStale, Projector, Transport};

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawStack {
    #[serde(default)]
    pub plugin_path: Vec<Spanned<String>>,
    pub robot: Spanned<RawRobot>,
    #[serde(default)]
    pub inputs: BTreeMap<Spanned<String>, Spanned<RawInput>>,
    #[serde(default)]
    pub perception: BTreeMap<Spanned<String>, Spanned<RawPerception>>,
    #[serde(default)]
    pub task: Option<Spanned<Vec<Spanned<RawTask>>>>,
    #[serde(default)]
    pub composer: Option<Spanned<RawComposer>>,
    #[serde(default)]
    pub limits: Option<Spanned<RawLimits>>,
    pub output: Spanned<RawOutput>,
    #[serde(default)]
    pub monitor: Option<Spanned<RawMonitor>>,
    #[serde(default)]
    pub zenoh: Option<Spanned<RawZenoh>>,
    #[serde(default)]
    pub plugins: Option<Spanned<RawIsolation>>,
    #[serde(default)]
    pub ros2: Option<Spanned<RawRos2>>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRobot {
    pub urdf: Spanned<String>,
    pub base: Spanned<String>,
    pub tip: Spanned<String>,
    pub rate_hz: Option<Spanned<f64>>,
    pub qdd_max: Option<Vec<Spanned<f64>>>,
    pub jerk_max: Option<Vec<Spanned<f64>>>,
    #[serde(default)]
    pub package_path: Vec<Spanned<String>>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawInput {
    pub transport: Spanned<Transport>,
    pub topic: Spanned<String>,
    pub kind: Spanned<InputKind>,
    pub calibration: Option<Spanned<String>>,
    pub max_age_ms: Option<Spanned<f64>>,
    pub on_stale: Option<Spanned<OnStale>>,
}

/// One struct for both perception kinds; which keys are allowed depends on the
/// kind of the input it names, checked after deserialisation.
#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPerception {
    // tactile
    pub threshold: Option<Spanned<f64>>,
    pub min_taxels: Option<Spanned<u32>>,
    // tof
    pub max_distance: Option<Spanned<f64>>,
    pub eps: Option<Spanned<f64>>,
    pub min_points: Option<Spanned<u32>>,
    pub self_filter_margin: Option<Spanned<f64>>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTask {
    pub name: Spanned<String>,
    pub plugin: Spanned<String>,
    #[serde(default)]
    pub uses: Vec<Spanned<String>>,
    pub on_error: Option<Spanned<OnError>>,
    pub isolation: Option<Spanned<Isolation>>,
    pub deadline_ms: Option<Spanned<f64>>,
    pub memory_mb: Option<Spanned<f64>>,
    pub restart: Option<Spanned<u32>>,
    #[serde(default)]
    pub params: Option<Spanned<toml::Table>>,
}

/// `[plugins]`: how plugins run unless a task says otherwise.
#[derive(Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct RawIsolation {
    pub isolation: Option<Spanned<Isolation>>,
    pub deadline_ms: Option<Spanned<f64>>,
    pub memory_mb: Option<Spanned<f64>>,
    pub restart: Option<Spanned<u32>>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawComposer {
    pub damping: Option<Spanned<f64>>,
    pub sigma_threshold: Option<Spanned<f64>>,
    pub projector: Option<Spanned<Projector>>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLimits {
    pub joint_limit_margin: Option<Spanned<f64>>,
    pub joint_limit_gain: Option<Spanned<f64>>,
    pub velocity_scale: Option<Spanned<f64>>,
    pub max_overruns: Option<Spanned<u32>>,
    pub stall_ms: Option<Spanned<f64>>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawOutput {
    pub transport: Spanned<Transport>,
    pub topic: Spanned<String>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawMonitor {
    pub enabled: Option<bool>,
    pub key_prefix: Option<Spanned<String>>,
    pub rate_hz: Option<Spanned<f64>>,
    pub allow_remote_writes: Option<bool>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawZenoh {
    pub config: Option<Spanned<String>>,
}

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRos2 {
    pub domain_id: Option<Spanned<i64>>,
    pub router: Option<Spanned<String>>,
    pub mode: Option<Spanned<String>>,
    pub node: Option<Spanned<String>>,
    pub namespace: Option<Spanned<String>>,
    pub attachment: Option<Spanned<String>>,
    pub stop_topic: Option<Spanned<String>>,
    pub monitor_topic: Option<Spanned<String>>,
    pub stamps: Option<Spanned<String>>,
}
