//! `priostack check`: validate a stack file and load every plugin without
//! moving anything.

use anyhow::Result;
use priostack_engine::config::Stack;
use std::path::PathBuf;

/// Arguments of `priostack check`.
#[derive(clap::Args, Debug)]
pub struct CheckArgs {
    /// Stack file.
    pub stack: PathBuf,
}

/// Load the stack and its plugins; print the resolved stack.
pub fn run(args: &CheckArgs) -> Result<()> {
    let stack = Stack::load(&args.stack)?;
    let runtime = priostack_plugin_host::runtime(stack)?;
    let stack = runtime.stack();
    let model = runtime.model();
    println!("stack {}: ok", stack.path.display());
    println!(
        "robot {} → {} ({} joints, {} links), {} Hz",
        stack.robot.base,
        stack.robot.tip,
        model.dof(),
        model.link_names().len(),
        stack.robot.rate_hz
    );
    for (name, input) in &stack.inputs {
        println!(
            "input {name}: {} via {:?} on `{}` (max age {} ms, on stale: {:?})",
            input.kind.as_str(),
            input.transport,
            input.topic,
            input.max_age_ms,
            input.on_stale
        );
    }
    if stack.uses_ros2() {
        ros2(stack)?;
    }
    println!("priority  task            plugin             version   inputs");
    for (i, ((name, (plugin, version)), task)) in runtime
        .task_names()
        .zip(runtime.task_plugins())
        .zip(&stack.tasks)
        .enumerate()
    {
        println!(
            "{:<9} {name:<15} {plugin:<18} {version:<9} {}",
            i + 1,
            task.uses.join(",")
        );
    }
    Ok(())
}

/// The ROS 2 side of the stack: the node and, per topic, its type and the
/// key expression rmw_zenoh peers use (to compare with `ros2 topic info`).
fn ros2(stack: &Stack) -> Result<()> {
    use priostack_engine::config::{InputKind, Transport};
    use priostack_engine::wire::MsgType;
    use priostack_ros2::msgs::RosMsg;
    use priostack_ros2::names;
    let r = &stack.ros2;
    let domain = match r.domain_id {
        Some(d) => d.to_string(),
        None => format!("{} (ROS_DOMAIN_ID)", crate::wiring::env_domain_id()?),
    };
    let ns = names::namespace(&r.namespace)?;
    println!(
        "ROS 2: node {ns}/{}, domain {domain}, {} to {}, attachment {}, stamps {}",
        r.node, r.mode, r.router, r.attachment, r.stamps
    );
    let domain_id = r.domain_id.map_or_else(crate::wiring::env_domain_id, Ok)?;
    let show = |topic: &str, msg: RosMsg, dir: &str| -> Result<()> {
        let fq = names::fully_qualified(topic, &ns)?;
        println!(
            "  {dir} {fq}: {} ({})",
            msg.desc().name,
            priostack_ros2::data_key(domain_id, &fq, msg)
        );
        Ok(())
    };
    for input in stack
        .inputs
        .values()
        .filter(|i| i.transport == Transport::Ros2)
    {
        let msg = match input.kind {
            InputKind::JointState => RosMsg::JointState,
            InputKind::Tactile => RosMsg::for_wire(MsgType::Tactile),
            InputKind::Tof => RosMsg::for_wire(MsgType::Tof),
            InputKind::Bytes => RosMsg::for_wire(MsgType::Bytes),
        };
        show(&input.topic, msg, "in ")?;
    }
    if stack.output.transport == Transport::Ros2 {
        show(&stack.output.topic, RosMsg::Float64MultiArray, "out")?;
        show(&r.stop_topic, RosMsg::Bool, "out")?;
    }
    if stack.monitor.enabled {
        show(&r.monitor_topic, RosMsg::String, "out")?;
    }
    Ok(())
}
