//! Building a [`RobotModel`] from URDF text: chain extraction, validation, capsules.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::Capsule;
use crate::meshes::MeshRef;
use priostack_geometry::ConvexHull;

/// Kind of a movable joint of the chain.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about the axis, bounded position.
    Revolute,
    /// Rotation about the axis, unbounded position.
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

/// Joint limits by joint (dof) index. Continuous joints have `±inf` position limits; a joint
/// without a positive velocity limit in the URDF (allowed for continuous joints only) has
/// `qd_max = inf`.
#[derive(Clone, Debug, PartialEq)]
pub struct JointLimits {
    /// Lower position limits, rad or m.
    pub q_min: Vec<f64>,
    /// Upper position limits, rad or m.
    pub q_max: Vec<f64>,
    /// Velocity limits (symmetric), rad/s or m/s.
    pub qd_max: Vec<f64>,
}

/// Errors of building a [`RobotModel`].
#[derive(thiserror::Error, Debug)]
pub enum RobotError {
    /// The URDF file could not be read.
    #[error("cannot read URDF file {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The URDF text is not valid URDF XML.
    #[error("URDF {path}: {message}")]
    Parse {
        /// The file, or `<string>` for [`RobotModel::from_urdf_str`].
        path: String,
        /// The parser's message.
        message: String,
    },
    /// The base or tip link named in the request is not in the URDF.
    #[error("URDF {path}: {role} link '{name}' not found; available links: {available}")]
    UnknownLink {
        /// The file, or `<string>`.
        path: String,
        /// `"base"` or `"tip"`.
        role: &'static str,
        /// The missing link.
        name: String,
        /// Comma-separated names of all links of the URDF, in file order.
        available: String,
    },
    /// The tip is not a descendant of the base.
    #[error(
        "URDF {path}: no kinematic chain from base '{base}' to tip '{tip}' (tip is not below base)"
    )]
    NoChain {
        /// The file, or `<string>`.
        path: String,
        /// The requested base link.
        base: String,
        /// The requested tip link.
        tip: String,
    },
    /// The links and joints do not form a tree (several parents, or a cycle).
    #[error("URDF {path}: link '{link}' {message}")]
    NotTree {
        /// The file, or `<string>`.
        path: String,
        /// The offending link.
        link: String,
        /// What is wrong.
        message: String,
    },
    /// A joint is malformed or of a kind the chain cannot contain.
    #[error("URDF {path}: joint '{joint}': {reason}")]
    BadJoint {
        /// The file, or `<string>`.
        path: String,
        /// The joint.
        joint: String,
        /// What is wrong.
        reason: String,
    },
    /// A collision geometry of a model link is malformed.
    #[error("URDF {path}: link '{link}' collision #{index}: {reason}")]
    BadGeometry {
        /// The file, or `<string>`.
        path: String,
        /// The link.
        link: String,
        /// Index of the `<collision>` element within the link.
        index: usize,
        /// What is wrong.
        reason: String,
    },
}

/// One model link: how its frame follows from its parent's.
#[derive(Clone, Debug)]
pub(super) struct LinkSpec {
    /// Parent link index (0 for the base itself, never read for it).
    pub(super) parent: usize,
    /// parent ← joint frame (the URDF joint origin); identity for the base.
    pub(super) origin: Isometry3<f64>,
    /// Joint (dof) index of the movable joint between parent and this link, if any.
    pub(super) joint: Option<usize>,
    /// Number of joints that move this link: joints `0..moving` (dofs follow the path order).
    pub(super) moving: usize,
}

/// A serial chain base → tip extracted from a URDF, with the links fixed to it and their
/// collision capsules. Immutable after construction.
#[derive(Clone, Debug)]
pub struct RobotModel {
    pub(super) joint_names: Vec<String>,
    pub(super) kinds: Vec<JointKind>,
    /// Unit joint axes in the joint frame, by joint index.
    pub(super) axes: Vec<Unit<Vector3<f64>>>,
    pub(super) limits: JointLimits,
    pub(super) link_names: Vec<String>,
    pub(super) links: Vec<LinkSpec>,
    pub(super) tip: usize,
    pub(super) capsules: Vec<Capsule>,
    /// Convex pieces of the URDF's `<box>` collisions.
    pub(super) boxes: Vec<ConvexHull>,
    /// The URDF's `<mesh>` collisions, read by [`RobotModel::body`].
    pub(super) meshes: Vec<MeshRef>,
    pub(super) urdf_dir: Option<PathBuf>,
    /// The file, or `<string>`, for messages.
    pub(super) source: String,
}

const STRING_SOURCE: &str = "<string>";

impl RobotModel {
    /// Reads the URDF file at `path` and extracts the chain from link `base` to link `tip`.
    pub fn from_urdf_file(path: &Path, base: &str, tip: &str) -> Result<RobotModel, RobotError> {
        // Checked before reading: a huge file is refused without loading it.
        if let Ok(m) = std::fs::metadata(path)
            && m.len() > URDF_MAX_BYTES as u64
        {
            return Err(RobotError::Parse {
                path: path.display().to_string(),
                message: format!(
                    "{} bytes, more than the {URDF_MAX_BYTES} a URDF may have",
                    m.len()
                ),
            });
        }
        let xml = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut model = build(&xml, &path.display().to_string(), base, tip)?;
        model.urdf_dir = path.parent().map(|d| {
            if d.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                d.to_path_buf()
            }
        });
        Ok(model)
    }

    /// Parses URDF text and extracts the chain from link `base` to link `tip`.
    pub fn from_urdf_str(xml: &str, base: &str, tip: &str) -> Result<RobotModel, RobotError> {
        build(xml, STRING_SOURCE, base, tip)
    }

    /// Number of movable joints on the chain.
    pub fn dof(&self) -> usize {
        self.joint_names.len()
    }

    /// Movable joint names, base to tip (the order of `q`).
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Movable joint kinds, by joint index.
    pub fn joint_kinds(&self) -> &[JointKind] {
        &self.kinds
    }

    /// Link names by link index. `[0]` is the base. Contains every link on the base→tip path
    /// and every link attached to a path link through fixed joints only (so with tip =
    /// `panda_link8` there are still `panda_hand` and `panda_tcp`). Links behind movable joints
    /// off the path (fingers) are not part of the model. Path links come first, in order.
    pub fn link_names(&self) -> &[String] {
        &self.link_names
    }

    /// Link index of `name`, if it is part of the model.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.link_names.iter().position(|n| n == name)
    }

    /// Parent link index of `link` (`None` for the base). Parents have smaller indices.
    ///
    /// # Panics
    /// If `link` is out of range.
    pub fn link_parent(&self, link: usize) -> Option<usize> {
        (link != 0).then(|| self.links[link].parent)
    }

    /// Base link index: always 0.
    pub fn base(&self) -> usize {
        0
    }

    /// Tip link index.
    pub fn tip(&self) -> usize {
        self.tip
    }

    /// Joint limits by joint index.
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// Collision capsules of all model links: URDF `capsule` and `cylinder` collision
    /// geometry (a cylinder becomes the capsule of the same radius and axis segment), and
    /// `sphere` (a zero-length capsule). Boxes and meshes are convex pieces of
    /// [`RobotModel::body`].
    pub fn capsules(&self) -> &[Capsule] {
        &self.capsules
    }

    /// joint frame ← child frame for joint `j` at position `q`.
    pub(super) fn joint_motion(&self, j: usize, q: f64) -> Isometry3<f64> {
        let axis = self.axes[j];
        match self.kinds[j] {
            JointKind::Revolute | JointKind::Continuous => Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&axis, q),
            ),
            JointKind::Prismatic => Isometry3::from_parts(
                Translation3::from(axis.into_inner() * q),
                UnitQuaternion::identity(),
            ),
        }
    }
}

/// URDF pose → isometry. URDF rpy is fixed-axis roll, pitch, yaw: R = Rz(y) Ry(p) Rx(r), which
/// is exactly nalgebra's `from_euler_angles(r, p, y)`.
pub(super) fn pose_to_isometry(pose: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = pose.xyz.0;
    let [r, p, yaw] = pose.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(r, p, yaw),
    )
}

fn pose_is_finite(pose: &urdf_rs::Pose) -> bool {
    pose.xyz
        .0
        .iter()
        .chain(pose.rpy.0.iter())
        .all(|v| v.is_finite())
}

/// Largest URDF accepted, bytes (the Panda's is 12 kB; meshes are separate
/// files this loader never reads).
pub const URDF_MAX_BYTES: usize = 16 << 20;
/// Most attributes one URDF element may carry (URDF's widest, `<inertia>`,
/// has 6; ROS extension elements a few more).
const URDF_MAX_ATTRIBUTES: usize = 64;
/// Most namespace declarations a URDF may carry.
const URDF_MAX_NAMESPACES: usize = 16;
/// Deepest element nesting accepted (a URDF is 4 deep; `<gazebo>` and
/// `<ros2_control>` blocks a few more).
const URDF_MAX_DEPTH: usize = 64;

/// Refuses XML shaped to exhaust the parser before it runs: quick-xml
/// 0.39 (all urdf-rs releases use it) checks duplicate attributes in time
/// quadratic in their number (RUSTSEC-2026-0194) and keeps every namespace
/// declaration (RUSTSEC-2026-0195). The pass uses quick-xml's own lexer,
/// which runs in linear time without those checks, so comments,
/// processing instructions, CDATA, DOCTYPE and quoted values are what they
/// are (a banner comment full of `=` is a comment); entity declarations
/// are refused (URDF has no use for them). Malformed XML is refused here
/// too, with its line and column, which urdf-rs's errors do not give.
pub(super) fn guard_xml(xml: &str, src: &str) -> Result<(), RobotError> {
    use quick_xml::events::Event;
    let refuse = |at: usize, what: String| {
        let (line, col) = priostack_location::line_col(xml, at);
        RobotError::Parse {
            path: src.to_string(),
            message: format!("{line}:{col}: {what}"),
        }
    };
    if xml.len() > URDF_MAX_BYTES {
        return Err(refuse(
            0,
            format!(
                "{} bytes, more than the {URDF_MAX_BYTES} a URDF may have",
                xml.len()
            ),
        ));
    }
    let mut reader = quick_xml::Reader::from_str(xml);
    let (mut depth, mut namespaces) = (0usize, 0usize);
    loop {
        let at = reader.buffer_position() as usize;
        let event = reader.read_event().map_err(|e| {
            refuse(
                reader.error_position() as usize,
                format!("not well-formed XML: {e}"),
            )
        })?;
        let element = match &event {
            Event::Start(e) | Event::Empty(e) => e,
            Event::End(_) => {
                depth = depth.saturating_sub(1);
                continue;
            }
            Event::DocType(d) => {
                if d.windows(8).any(|w| w.eq_ignore_ascii_case(b"<!ENTITY")) {
                    return Err(refuse(
                        at,
                        "a DOCTYPE declaring entities (URDF does not use them; entity \
                         expansion is refused)"
                            .into(),
                    ));
                }
                continue;
            }
            Event::Eof => return Ok(()),
            _ => continue,
        };
        if matches!(event, Event::Start(_)) {
            depth += 1;
            if depth > URDF_MAX_DEPTH {
                return Err(refuse(
                    at,
                    format!("elements nested more than {URDF_MAX_DEPTH} deep"),
                ));
            }
        }
        let mut attributes = element.attributes();
        attributes.with_checks(false);
        for (n, attribute) in attributes.enumerate() {
            if n == URDF_MAX_ATTRIBUTES {
                return Err(refuse(
                    at,
                    format!("an element with more than {URDF_MAX_ATTRIBUTES} attributes"),
                ));
            }
            let attribute = attribute.map_err(|e| refuse(at, format!("a bad attribute: {e}")))?;
            let key = attribute.key.as_ref();
            if key == b"xmlns" || key.starts_with(b"xmlns:") {
                namespaces += 1;
                if namespaces > URDF_MAX_NAMESPACES {
                    return Err(refuse(
                        at,
                        format!("more than {URDF_MAX_NAMESPACES} namespace declarations"),
                    ));
                }
            }
        }
    }
}

fn build(xml: &str, src: &str, base: &str, tip: &str) -> Result<RobotModel, RobotError> {
    guard_xml(xml, src)?;
    // A byte order mark is not XML (editors on Windows write one).
    let xml = xml.strip_prefix('\u{feff}').unwrap_or(xml);
    let robot = urdf_rs::read_from_string(xml).map_err(|e| RobotError::Parse {
        path: src.to_string(),
        message: e.to_string(),
    })?;
    let path = || src.to_string();

    let mut link_of: HashMap<&str, usize> = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if link_of.insert(l.name.as_str(), i).is_some() {
            return Err(RobotError::NotTree {
                path: path(),
                link: l.name.clone(),
                message: "is declared more than once".into(),
            });
        }
    }

    // parent_joint[urdf link] = the joint whose child it is; children[urdf link] = its joints.
    let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
    let mut joint_parent = Vec::with_capacity(robot.joints.len());
    let mut joint_child = Vec::with_capacity(robot.joints.len());
    for (ji, j) in robot.joints.iter().enumerate() {
        let lookup = |role: &str, name: &str| {
            link_of
                .get(name)
                .copied()
                .ok_or_else(|| RobotError::BadJoint {
                    path: path(),
                    joint: j.name.clone(),
                    reason: format!("{role} link '{name}' is not declared"),
                })
        };
        let p = lookup("parent", &j.parent.link)?;
        let c = lookup("child", &j.child.link)?;
        if let Some(other) = parent_joint[c] {
            return Err(RobotError::NotTree {
                path: path(),
                link: j.child.link.clone(),
                message: format!(
                    "is the child of two joints ('{}' and '{}')",
                    robot.joints[other].name, j.name
                ),
            });
        }
        parent_joint[c] = Some(ji);
        children[p].push(ji);
        joint_parent.push(p);
        joint_child.push(c);
    }

    let available = || {
        robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let find = |role: &'static str, name: &str| {
        link_of
            .get(name)
            .copied()
            .ok_or_else(|| RobotError::UnknownLink {
                path: path(),
                role,
                name: name.to_string(),
                available: available(),
            })
    };
    let base_u = find("base", base)?;
    let tip_u = find("tip", tip)?;

    // Walk up from the tip; a tree has at most `joints` steps, more means a cycle.
    let mut path_joints = Vec::new();
    let mut cur = tip_u;
    while cur != base_u {
        let Some(ji) = parent_joint[cur] else {
            return Err(RobotError::NoChain {
                path: path(),
                base: base.to_string(),
                tip: tip.to_string(),
            });
        };
        path_joints.push(ji);
        if path_joints.len() > robot.joints.len() {
            return Err(RobotError::NotTree {
                path: path(),
                link: robot.links[cur].name.clone(),
                message: "lies on a cycle of joints".into(),
            });
        }
        cur = joint_parent[ji];
    }
    path_joints.reverse();

    // Model links: the path, then links fixed to included links (breadth first).
    let mut included: Vec<usize> = vec![base_u];
    included.extend(path_joints.iter().map(|&ji| joint_child[ji]));
    let mut model_index: Vec<Option<usize>> = vec![None; robot.links.len()];
    for (mi, &u) in included.iter().enumerate() {
        model_index[u] = Some(mi);
    }
    let mut next = 0;
    while next < included.len() {
        let u = included[next];
        next += 1;
        for &ji in &children[u] {
            let c = joint_child[ji];
            if model_index[c].is_none() && robot.joints[ji].joint_type == urdf_rs::JointType::Fixed
            {
                model_index[c] = Some(included.len());
                included.push(c);
            }
        }
    }

    let mut joint_names = Vec::new();
    let mut kinds = Vec::new();
    let mut axes = Vec::new();
    let mut limits = JointLimits {
        q_min: Vec::new(),
        q_max: Vec::new(),
        qd_max: Vec::new(),
    };
    let mut links = Vec::with_capacity(included.len());
    links.push(LinkSpec {
        parent: 0,
        origin: Isometry3::identity(),
        joint: None,
        moving: 0,
    });
    for &u in &included[1..] {
        let ji = parent_joint[u].expect("non-base model links have a parent joint");
        let j = &robot.joints[ji];
        let bad = |reason: String| RobotError::BadJoint {
            path: path(),
            joint: j.name.clone(),
            reason,
        };
        if !pose_is_finite(&j.origin) {
            return Err(bad("origin xyz/rpy is not finite".into()));
        }
        let parent = model_index[joint_parent[ji]].expect("parents are included before children");
        let kind = match j.joint_type {
            urdf_rs::JointType::Fixed => None,
            urdf_rs::JointType::Revolute => Some(JointKind::Revolute),
            urdf_rs::JointType::Continuous => Some(JointKind::Continuous),
            urdf_rs::JointType::Prismatic => Some(JointKind::Prismatic),
            ref other => {
                return Err(bad(format!(
                    "type {other:?} is not supported on the chain (revolute, continuous, \
                     prismatic, fixed only)"
                )));
            }
        };
        let joint = match kind {
            None => None,
            Some(kind) => {
                if j.mimic.is_some() {
                    return Err(bad("mimic joints are not supported on the chain".into()));
                }
                let a = Vector3::from(j.axis.xyz.0);
                let n = a.norm();
                if !n.is_finite() || n < 1e-12 {
                    return Err(bad(format!(
                        "axis {:?} is zero or not finite",
                        j.axis.xyz.0
                    )));
                }
                let lim = &j.limit;
                let (lo, hi, vel) = match kind {
                    JointKind::Continuous => {
                        let v = if lim.velocity.is_finite() && lim.velocity > 0.0 {
                            lim.velocity
                        } else {
                            f64::INFINITY
                        };
                        (f64::NEG_INFINITY, f64::INFINITY, v)
                    }
                    _ => {
                        if !(lim.lower.is_finite() && lim.upper.is_finite())
                            || lim.lower > lim.upper
                        {
                            return Err(bad(format!(
                                "limit lower={} upper={} must be finite with lower <= upper",
                                lim.lower, lim.upper
                            )));
                        }
                        if !(lim.velocity.is_finite() && lim.velocity > 0.0) {
                            return Err(bad(format!(
                                "limit velocity={} must be > 0 (missing <limit>?)",
                                lim.velocity
                            )));
                        }
                        (lim.lower, lim.upper, lim.velocity)
                    }
                };
                joint_names.push(j.name.clone());
                kinds.push(kind);
                axes.push(Unit::new_normalize(a));
                limits.q_min.push(lo);
                limits.q_max.push(hi);
                limits.qd_max.push(vel);
                Some(kinds.len() - 1)
            }
        };
        let moving = match joint {
            Some(d) => d + 1,
            None => links[parent].moving,
        };
        links.push(LinkSpec {
            parent,
            origin: pose_to_isometry(&j.origin),
            joint,
            moving,
        });
    }

    let (mut capsules, mut boxes, mut meshes) = (Vec::new(), Vec::new(), Vec::new());
    for (mi, &u) in included.iter().enumerate() {
        let link = &robot.links[u];
        for (ci, col) in link.collision.iter().enumerate() {
            let bad = |reason: String| RobotError::BadGeometry {
                path: path(),
                link: link.name.clone(),
                index: ci,
                reason,
            };
            if !pose_is_finite(&col.origin) {
                return Err(bad("origin xyz/rpy is not finite".into()));
            }
            let t = pose_to_isometry(&col.origin);
            let (radius, length) = match &col.geometry {
                urdf_rs::Geometry::Capsule { radius, length }
                | urdf_rs::Geometry::Cylinder { radius, length } => (*radius, *length),
                urdf_rs::Geometry::Sphere { radius } => (*radius, 0.0),
                urdf_rs::Geometry::Box { size } => {
                    let half = Vector3::from(size.0) / 2.0;
                    if !half.iter().all(|h| h.is_finite() && *h > 0.0) {
                        return Err(bad(format!("box size {:?} must be finite and > 0", size.0)));
                    }
                    boxes.push(ConvexHull::from_box(mi, half, &t).map_err(|e| bad(e.to_string()))?);
                    continue;
                }
                urdf_rs::Geometry::Mesh { filename, scale } => {
                    let scale = Vector3::from(scale.map_or([1.0; 3], |s| s.0));
                    if !scale.iter().all(|s| s.is_finite() && *s != 0.0) {
                        return Err(bad(format!(
                            "mesh scale {:?} must be finite and non-zero",
                            scale.as_slice()
                        )));
                    }
                    meshes.push(MeshRef {
                        link: mi,
                        index: ci,
                        uri: filename.clone(),
                        scale,
                        origin: t,
                    });
                    continue;
                }
            };
            if !(radius.is_finite() && radius >= 0.0 && length.is_finite() && length >= 0.0) {
                return Err(bad(format!(
                    "radius={radius} length={length} must be finite and >= 0"
                )));
            }
            let half = Vector3::new(0.0, 0.0, 0.5 * length);
            capsules.push(Capsule {
                link: mi,
                a: (t * nalgebra::Point3::from(-half)).coords,
                b: (t * nalgebra::Point3::from(half)).coords,
                radius,
            });
        }
    }

    Ok(RobotModel {
        joint_names,
        kinds,
        axes,
        limits,
        link_names: included
            .iter()
            .map(|&u| robot.links[u].name.clone())
            .collect(),
        links,
        tip: path_joints.len(),
        capsules,
        boxes,
        meshes,
        urdf_dir: None,
        source: src.to_string(),
    })
}
