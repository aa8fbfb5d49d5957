//! `priostack robot`: forward kinematics and a point Jacobian of a URDF chain as
//! JSON, for users debugging their robot descriptions.

use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use priostack_engine::robot::{Kinematics, RobotModel};
use serde_json::{Value, json};
use std::path::PathBuf;

/// Arguments of `priostack robot`.
#[derive(clap::Args, Debug)]
pub struct RobotArgs {
    /// URDF file.
    pub urdf: PathBuf,
    /// Base link of the chain.
    #[arg(long)]
    pub base: String,
    /// Tip link of the chain.
    #[arg(long)]
    pub tip: String,
    /// Joint positions, comma-separated (one per joint of the chain).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub q: Vec<f64>,
    /// Link whose point's Jacobian is printed (default: the tip).
    #[arg(long)]
    pub link: Option<String>,
    /// Point in the link's frame (default: its origin), comma-separated.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub point: Option<Vec<f64>>,
}

/// Compute the JSON document.
pub fn describe(args: &RobotArgs) -> Result<Value> {
    let model = RobotModel::from_urdf_file(&args.urdf, &args.base, &args.tip)?;
    if args.q.len() != model.dof() {
        bail!(
            "--q has {} values but the chain {} → {} has {} joints ({})",
            args.q.len(),
            args.base,
            args.tip,
            model.dof(),
            model.joint_names().join(", ")
        );
    }
    if let Some(bad) = args.q.iter().find(|v| !v.is_finite()) {
        bail!("--q contains a non-finite value {bad}");
    }
    let mut kin = Kinematics::new(&model);
    kin.update(&model, &args.q);
    let link = match &args.link {
        None => model.tip(),
        Some(name) => model.link_index(name).with_context(|| {
            format!(
                "--link {name}: not in the chain (links: {})",
                model.link_names().join(", ")
            )
        })?,
    };
    let local = match &args.point {
        None => Vector3::zeros(),
        Some(p) if p.len() == 3 && p.iter().all(|v| v.is_finite()) => {
            Vector3::new(p[0], p[1], p[2])
        }
        Some(p) => bail!("--point needs three finite numbers x,y,z, got {p:?}"),
    };
    let point = kin.frame(link) * nalgebra::Point3::from(local);
    let n = model.dof();
    let mut jac = vec![0.0; 3 * n];
    kin.point_jacobian(&model, link, &point.coords, &mut jac, n, 1);
    let frames: serde_json::Map<String, Value> = model
        .link_names()
        .iter()
        .zip(kin.frames())
        .map(|(name, iso)| {
            let r = iso.rotation.to_rotation_matrix();
            let m = r.matrix();
            let t = iso.translation.vector;
            (
                name.clone(),
                json!({
                    "position": [t.x, t.y, t.z],
                    "rotation": (0..3).map(|i| (0..3).map(|j| m[(i, j)]).collect::<Vec<_>>()).collect::<Vec<_>>(),
                }),
            )
        })
        .collect();
    Ok(json!({
        "joints": model.joint_names(),
        "q": args.q,
        "frames": frames,
        "jacobian_link": model.link_names()[link],
        "jacobian_point": [point.x, point.y, point.z],
        "jacobian": (0..3).map(|r| jac[r * n..(r + 1) * n].to_vec()).collect::<Vec<_>>(),
    }))
}

/// Run `priostack robot`.
pub fn run(args: &RobotArgs) -> Result<()> {
    let doc = describe(args)?;
    println!("{}", serde_json::to_string_pretty(&doc)?);
    Ok(())
}
