//! Generators for the committed sensor description files of the simulated
//! Panda: `configs/skins/panda.toml` (tactile skin on the forearm and the hand)
//! and `configs/sensors/tof_ring.toml` (eight VL53L5CX around the elbow).
//!
//! The files are data shared with real robots; these generators only make the
//! simulated layout reproducible. A test checks that the committed files equal
//! the generator output; regenerate with
//! `PRIOSTACK_REGEN=1 cargo test -p priostack-sim layout::`.

use std::f64::consts::PI;
use std::fmt::Write as _;

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use parry3d_f64::query::{Ray, RayCast};
use priostack_engine::robot::ConvexHull;

/// Taxel pitch of the CySkin patches, metres (paper, Section IV).
pub const PITCH: f64 = 0.0075;
/// Taxel diameter, metres.
pub const TAXEL_DIAMETER: f64 = 0.0035;
/// Distance of the skin surface outside the link capsules, metres.
pub const SKIN_OFFSET: f64 = 0.004;
/// Raw value with nothing touching.
pub const BASELINE: u16 = 10000;
/// Smallest raw value the sensor reports.
pub const MIN_RAW: u16 = 1000;
/// Largest raw value the sensor reports.
pub const MAX_RAW: u16 = 35000;
/// Two taxels closer than this are neighbours: the 4-neighbourhood of the
/// grid (diagonals are at ≈ 1.41 pitch) plus seams between surfaces.
pub const NEIGHBOUR_DISTANCE: f64 = 1.3 * PITCH;

/// One generated taxel, link frame.
#[derive(Clone, Debug, PartialEq)]
pub struct TaxelSpec {
    /// Global id (index over all patches).
    pub id: usize,
    /// Position on the skin surface, link frame, metres.
    pub position: Point3<f64>,
    /// Outward unit normal, link frame.
    pub normal: Vector3<f64>,
    /// Global ids of adjacent taxels (symmetric relation).
    pub neighbours: Vec<usize>,
}

/// One generated patch: taxels on one link.
#[derive(Clone, Debug, PartialEq)]
pub struct PatchSpec {
    /// Patch name.
    pub name: String,
    /// Link the patch is attached to.
    pub link: String,
    /// Taxels, ids consecutive.
    pub taxels: Vec<TaxelSpec>,
}

/// A capsule in a link frame: segment `a`–`b`, radius.
#[derive(Clone, Copy, Debug)]
struct Cap {
    a: Vector3<f64>,
    b: Vector3<f64>,
    r: f64,
}

impl Cap {
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        let ab = self.b - self.a;
        let t = ((p - self.a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        (p - (self.a + ab * t)).norm()
    }
}

/// Capsule of the appendix of docs/ARCHITECTURE.md: centre, half length along `axis`, radius.
fn cap(center: [f64; 3], axis: [f64; 3], length: f64, r: f64) -> Cap {
    let c = Vector3::from(center);
    let u = Vector3::from(axis);
    Cap {
        a: c - u * (length / 2.0),
        b: c + u * (length / 2.0),
        r,
    }
}

/// The forearm (panda_link5) capsules.
fn link5_capsules() -> [Cap; 2] {
    [
        cap([0.0, 0.0, -0.26], [0.0, 0.0, 1.0], 0.10, 0.06),
        cap([0.0, 0.08, -0.13], [0.0, 0.0, 1.0], 0.14, 0.025),
    ]
}

/// The hand (panda_hand) capsules: body and fingers.
fn hand_capsules() -> [Cap; 2] {
    [
        cap([0.0, 0.0, 0.04], [0.0, 1.0, 0.0], 0.10, 0.04),
        cap([0.0, 0.0, 0.10], [0.0, 1.0, 0.0], 0.10, 0.02),
    ]
}

/// Taxels on the cylinder around capsule `c` at radius `c.r + SKIN_OFFSET`,
/// `rings` rings centred `shift` metres along the axis from the segment's middle, as many taxels around as fit at the
/// pitch; kept only where `keep` says so and outside every other capsule of
/// the link (the skin cannot lie inside the body).
fn cylinder(
    c: &Cap,
    others: &[Cap],
    rings: usize,
    shift: f64,
    keep: impl Fn(&Vector3<f64>) -> bool,
    out: &mut Vec<(Point3<f64>, Vector3<f64>)>,
) {
    let axis = (c.b - c.a).normalize();
    // A fixed reference perpendicular to the axis, so angle 0 is reproducible.
    let reference = if axis.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (reference - axis * reference.dot(&axis)).normalize();
    let e2 = axis.cross(&e1);
    let radius = c.r + SKIN_OFFSET;
    let around = (2.0 * PI * radius / PITCH).round() as usize;
    let mid = (c.a + c.b) / 2.0;
    for k in 0..rings {
        let s = shift + (k as f64 - (rings as f64 - 1.0) / 2.0) * PITCH;
        for m in 0..around {
            let phi = 2.0 * PI * m as f64 / around as f64;
            let n = e1 * phi.cos() + e2 * phi.sin();
            let p = mid + axis * s + n * radius;
            let inside_other = others
                .iter()
                .any(|o| o.distance(&p) < o.r + SKIN_OFFSET - 1e-9);
            if keep(&p) && !inside_other {
                out.push((Point3::from(p), n));
            }
        }
    }
}

/// Attach ids and distance-based neighbours to surface samples.
fn patch(
    name: &str,
    link: &str,
    first_id: usize,
    samples: &[(Point3<f64>, Vector3<f64>)],
) -> PatchSpec {
    let taxels = samples
        .iter()
        .enumerate()
        .map(|(i, (p, n))| TaxelSpec {
            id: first_id + i,
            position: *p,
            normal: *n,
            neighbours: samples
                .iter()
                .enumerate()
                .filter(|&(j, (q, _))| j != i && (q - p).norm() <= NEIGHBOUR_DISTANCE)
                .map(|(j, _)| first_id + j)
                .collect(),
        })
        .collect();
    PatchSpec {
        name: name.to_string(),
        link: link.to_string(),
        taxels,
    }
}

/// The simulated Panda skin: ≈580 taxels around the thick forearm capsule of
/// panda_link5 and ≈560 on the hand body and fingers of panda_hand, on a
/// 7.5 mm grid 4 mm outside the capsules, normals radial; none inside the
/// link's shell (`forearm_shell`, `hand_shell`: the links' collision hulls,
/// link frames), which bulges past the capsules in places.
pub fn panda_skin_layout(forearm_shell: &ConvexHull, hand_shell: &ConvexHull) -> Vec<PatchSpec> {
    let outside =
        |shell: &ConvexHull, p: &Vector3<f64>| !shell.within_local(&Point3::from(*p), 0.0);
    let [arm, wrist] = link5_capsules();
    let mut forearm = Vec::new();
    // Shifted towards the elbow (−z), clear of the thin wrist capsule.
    let on_forearm = |p: &Vector3<f64>| outside(forearm_shell, p);
    cylinder(&arm, &[wrist], 11, -0.0125, on_forearm, &mut forearm);

    let [body, fingers] = hand_capsules();
    let mut hand = Vec::new();
    // The side of the hand body facing the flange (hand z < 0) is the mount.
    let on_hand = |p: &Vector3<f64>| outside(hand_shell, p);
    cylinder(
        &body,
        &[fingers],
        14,
        0.0,
        |p| p.z >= 0.0 && on_hand(p),
        &mut hand,
    );
    cylinder(&fingers, &[body], 14, 0.0, on_hand, &mut hand);

    let forearm = patch("forearm", "panda_link5", 0, &forearm);
    let hand = patch("hand", "panda_hand", forearm.taxels.len(), &hand);
    vec![forearm, hand]
}

/// Rounds to 6 decimals and removes the sign of zero so the text is stable.
fn num(x: f64) -> String {
    let r = (x * 1e6).round() / 1e6;
    let r = if r == 0.0 { 0.0 } else { r };
    format!("{r:.6}")
}

fn vec3(v: &[f64]) -> String {
    format!("[{}, {}, {}]", num(v[0]), num(v[1]), num(v[2]))
}

/// The text of `configs/skins/panda.toml`, laid out by [`panda_skin_layout`].
pub fn generate_panda_skin(forearm_shell: &ConvexHull, hand_shell: &ConvexHull) -> String {
    let mut s = String::new();
    s.push_str(
        "# Tactile skin of the simulated Panda (CySkin-like capacitive taxels).\n\
         # Generated by priostack_sim::layout::generate_panda_skin; do not edit by hand:\n\
         # regenerate with `PRIOSTACK_REGEN=1 cargo test -p priostack-sim layout::`.\n\
         # Positions and outward unit normals in the link frame (metres); global ids from 0;\n\
         # neighbours = taxels closer than 1.3 pitch (grid 4-neighbourhood), symmetric.\n\
         # Readings are raw u16 counts, one per taxel in id order: baseline = an unloaded\n\
         # taxel, min_raw..max_raw = the effective range (readings are clamped into it).\n\
         # counts_per_newton (optional, in [skin]): counts above baseline per newton on one\n\
         # taxel; monitoring's force_n = force / counts_per_newton (docs/PAYLOADS.md,\n\
         # \"Tactile frames and the skin calibration\").\n\n",
    );
    let _ = writeln!(s, "[skin]");
    let _ = writeln!(s, "name = \"panda_skin\"");
    let _ = writeln!(s, "baseline = {BASELINE}");
    let _ = writeln!(s, "min_raw = {MIN_RAW}");
    let _ = writeln!(s, "max_raw = {MAX_RAW}");
    let _ = writeln!(s, "pitch = {PITCH}");
    let _ = writeln!(s, "taxel_diameter = {TAXEL_DIAMETER}");
    let _ = writeln!(
        s,
        "counts_per_newton = {:?}",
        crate::sim::SKIN_COUNTS_PER_NEWTON
    );
    for p in panda_skin_layout(forearm_shell, hand_shell) {
        let _ = writeln!(s, "\n[[patch]]");
        let _ = writeln!(s, "name = \"{}\"", p.name);
        let _ = writeln!(s, "link = \"{}\"", p.link);
        let _ = writeln!(s, "taxels = [");
        for t in &p.taxels {
            let nb: Vec<String> = t.neighbours.iter().map(|n| n.to_string()).collect();
            let _ = writeln!(
                s,
                "  {{ id = {}, position = {}, normal = {}, neighbours = [{}] }},",
                t.id,
                vec3(t.position.coords.as_slice()),
                vec3(t.normal.as_slice()),
                nb.join(", ")
            );
        }
        let _ = writeln!(s, "]");
    }
    s
}

/// Number of sensors in the elbow ring.
pub const RING_SENSORS: usize = 8;
/// Ring radius from the upper-arm axis (z of panda_link3), metres, where
/// the shell allows: a sensor whose direction meets link3's shell farther out
/// sits [`RING_STANDOFF`] outside the shell instead.
pub const RING_RADIUS: f64 = 0.075;
/// A sensor's face off the shell where the shell reaches past the ring radius
/// (the elbow housing toward joint 4), metres.
pub const RING_STANDOFF: f64 = 0.005;
/// Ring height along z of panda_link3 (the elbow end of the link3 capsule), metres.
pub const RING_Z: f64 = -0.07;

/// Mounting of ring sensor `k` on panda_link3: position and the rotation whose
/// z column (the view axis) is the radial outward direction at angle k·45°,
/// x tangential, y along the upper arm. The sensor sits at [`RING_RADIUS`],
/// or [`RING_STANDOFF`] outside `shell` (link3's collision hull, link frame)
/// where the shell reaches farther: never inside the arm.
pub fn ring_mount(k: usize, shell: &ConvexHull) -> (Vector3<f64>, Rotation3<f64>) {
    let phi = 2.0 * PI * k as f64 / RING_SENSORS as f64;
    let radial = Vector3::new(phi.cos(), phi.sin(), 0.0);
    let tangential = Vector3::new(-phi.sin(), phi.cos(), 0.0);
    let y = radial.cross(&tangential);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[tangential, y, radial]));
    let axis = Point3::new(0.0, 0.0, RING_Z);
    // From 1 m out along the radial back towards the axis: the first hit is
    // where the shell is in that direction.
    let far = 1.0;
    let ray = Ray::new(axis + radial * far, -radial);
    let surface = shell
        .shape()
        .cast_local_ray(&ray, far, true)
        .map_or(0.0, |t| far - t);
    let radius = RING_RADIUS.max(surface + RING_STANDOFF);
    (axis.coords + radial * radius, r)
}

/// The text of `configs/sensors/tof_ring.toml`, mounted around `shell`
/// (panda_link3's collision hull).
pub fn generate_tof_ring(shell: &ConvexHull) -> String {
    let mut s = String::new();
    s.push_str(
        "# Eight VL53L5CX time-of-flight sensors equally spaced around the Panda's elbow,\n\
         # facing radially outward from the upper arm (panda_link3 z axis), at 7.5 cm\n\
         # from that axis or 5 mm off Franka's link3 collision mesh where it reaches farther.\n\
         # Generated by priostack_sim::layout::generate_tof_ring; regenerate with\n\
         # `PRIOSTACK_REGEN=1 cargo test -p priostack-sim layout::`.\n\
         # position: link frame, metres; rpy: radians, R = Rz(yaw)·Ry(pitch)·Rx(roll);\n\
         # the sensor's z axis is its view axis.\n\
         # zones = zones per side: each sensor has zones × zones zones (8 → 8×8 = 64 zones\n\
         # per sensor, the ToF message's zones_per_sensor; 8 sensors → 512 per frame).\n\
         # Zone k of a sensor is row i = k / zones, column j = k % zones; i steps along the\n\
         # sensor's x, j along its y: the zone's centre direction is (tan θ_i, tan θ_j, 1)\n\
         # normalised, θ_m = (m − (zones − 1)/2)·fov_deg/zones\n\
         # (docs/PAYLOADS.md, \"ToF zone geometry\").\n\n",
    );
    let _ = writeln!(s, "[defaults]");
    let _ = writeln!(s, "zones = 8");
    let _ = writeln!(s, "fov_deg = 45.0");
    let _ = writeln!(s, "max_range = 4.0");
    let _ = writeln!(s, "rate_hz = 15.0");
    for k in 0..RING_SENSORS {
        let (p, r) = ring_mount(k, shell);
        let (roll, pitch, yaw) = r.euler_angles();
        let _ = writeln!(s, "\n[[tof]]");
        let _ = writeln!(s, "name = \"elbow_{k}\"");
        let _ = writeln!(s, "link = \"panda_link3\"");
        let _ = writeln!(s, "position = {}", vec3(p.as_slice()));
        let _ = writeln!(s, "rpy = {}", vec3(&[roll, pitch, yaw]));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d_f64::query::PointQuery;
    use std::path::PathBuf;

    fn repo_file(rel: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(rel)
    }

    /// The committed file must equal the generator; with PRIOSTACK_REGEN=1 it is rewritten.
    fn check_drift(rel: &str, text: &str) {
        let path = repo_file(rel);
        if std::env::var_os("PRIOSTACK_REGEN").is_some() {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, text).unwrap();
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_else(|e| {
            panic!("{}: {e}; regenerate with PRIOSTACK_REGEN=1", path.display())
        });
        assert!(
            committed == text,
            "{} differs from the generator; regenerate with \
             `PRIOSTACK_REGEN=1 cargo test -p priostack-sim layout::`",
            path.display()
        );
    }

    #[test]
    fn skin_file_matches_generator() {
        check_drift(
            "configs/skins/panda.toml",
            &generate_panda_skin(&shell("panda_link5"), &shell("panda_hand")),
        );
    }

    #[test]
    fn tof_file_matches_generator() {
        check_drift(
            "configs/sensors/tof_ring.toml",
            &generate_tof_ring(&link3_shell()),
        );
    }

    #[test]
    fn skin_counts_and_geometry() {
        let patches = panda_skin_layout(&shell("panda_link5"), &shell("panda_hand"));
        let forearm = &patches[0];
        let hand = &patches[1];
        assert!(
            (570..=610).contains(&forearm.taxels.len()),
            "{}",
            forearm.taxels.len()
        );
        assert!(
            (540..=620).contains(&hand.taxels.len()),
            "{}",
            hand.taxels.len()
        );
        let caps = |link: &str| -> Vec<Cap> {
            if link == "panda_link5" {
                link5_capsules().to_vec()
            } else {
                hand_capsules().to_vec()
            }
        };
        let mut next_id = 0;
        for p in &patches {
            let cs = caps(&p.link);
            let hull = shell(&p.link);
            for t in &p.taxels {
                // Never inside the arm's shell (parry's own point test).
                assert!(
                    !hull.shape().contains_local_point(&t.position),
                    "taxel {} inside the {} shell",
                    t.id,
                    p.link
                );
                assert_eq!(t.id, next_id);
                next_id += 1;
                assert!((t.normal.norm() - 1.0).abs() < 1e-12);
                // On the skin surface: just outside the nearest capsule, never inside one.
                let clearance = cs
                    .iter()
                    .map(|c| c.distance(&t.position.coords) - c.r)
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    (SKIN_OFFSET - 1e-9..=SKIN_OFFSET + 1e-9).contains(&clearance),
                    "taxel {} clearance {clearance}",
                    t.id
                );
                // Moving along the normal leaves the body.
                let out = t.position.coords + t.normal * 0.001;
                assert!(cs.iter().all(|c| c.distance(&out) - c.r > SKIN_OFFSET));
            }
        }
        // Neighbours: symmetric, not overlapping, at most 1.3 pitch apart; a grid has ≤ 4.
        let all: Vec<&TaxelSpec> = patches.iter().flat_map(|p| &p.taxels).collect();
        let mut four = 0;
        for t in &all {
            assert!(!t.neighbours.is_empty(), "taxel {} isolated", t.id);
            assert!(
                t.neighbours.len() <= 8,
                "taxel {}: {:?}",
                t.id,
                t.neighbours
            );
            four += usize::from(t.neighbours.len() == 4);
            for &n in &t.neighbours {
                assert!(
                    all[n].neighbours.contains(&t.id),
                    "{} -> {n} not symmetric",
                    t.id
                );
                let d = (all[n].position - t.position).norm();
                assert!(
                    d > TAXEL_DIAMETER && d <= NEIGHBOUR_DISTANCE,
                    "{} -> {n}: {d}",
                    t.id
                );
            }
        }
        assert!(four * 2 > all.len(), "most taxels are interior grid points");
    }

    /// The collision hull of `link`, from the shipped URDF and meshes.
    fn shell(link: &str) -> ConvexHull {
        let model = priostack_engine::robot::RobotModel::from_urdf_file(
            &repo_file("configs/robots/panda.urdf"),
            "panda_link0",
            "panda_tcp",
        )
        .unwrap();
        let l = model.link_index(link).unwrap();
        let body = model
            .body(&priostack_engine::robot::MeshSearch::default())
            .unwrap();
        body.hulls.into_iter().find(|h| h.link == l).unwrap()
    }

    fn link3_shell() -> ConvexHull {
        shell("panda_link3")
    }

    #[test]
    fn ring_faces_radially_outward_outside_the_shell() {
        let shell = link3_shell();
        let mut moved = 0;
        for k in 0..RING_SENSORS {
            let (p, r) = ring_mount(k, &shell);
            let (roll, pitch, yaw) = r.euler_angles();
            let rebuilt = Rotation3::from_euler_angles(roll, pitch, yaw);
            assert!((rebuilt.matrix() - r.matrix()).norm() < 1e-12);
            let z = r * Vector3::z();
            let radial = Vector3::new(p.x, p.y, 0.0);
            assert!(radial.norm() >= RING_RADIUS - 1e-12);
            assert!((z - radial / radial.norm()).norm() < 1e-12);
            assert!((p.z - RING_Z).abs() < 1e-12);
            // Outside the shell (the nearest shell point may be closer than the
            // standoff measured along the radial where the shell slants).
            let gap = shell
                .shape()
                .distance_to_local_point(&Point3::from(p), true);
            assert!(gap > 0.001, "sensor {k}: {gap} m off the shell");
            moved += usize::from(radial.norm() > RING_RADIUS + 1e-9);
        }
        // The elbow housing reaches past the ring radius towards joint 4.
        assert!(moved >= 1, "no sensor needed moving out");
    }
}
