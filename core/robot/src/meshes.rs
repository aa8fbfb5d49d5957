//! Collision meshes named by a URDF: where `package://`, `file://` and plain
//! mesh filenames are found ([`MeshSearch`]), and how a found file becomes
//! the convex pieces of the robot's [`Body`].
//!
//! Meshes are read only when something needs the robot's collision geometry
//! (the ToF self filter, the simulator), never for kinematics, so a URDF whose
//! meshes are not installed still drives `priostack robot` and stacks without
//! ToF inputs.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Vector3};
use priostack_geometry::{Body, ConvexHull};

use crate::{RobotError, RobotModel};

/// Largest mesh file read, bytes. Collision meshes are kilobytes; this bounds
/// what a hostile or mistaken file can make the loader allocate.
pub const MESH_MAX_BYTES: u64 = 64 << 20;

/// A `<collision>` mesh of a model link, as the URDF names it.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshRef {
    /// Link index.
    pub link: usize,
    /// Index of the `<collision>` element within the link.
    pub index: usize,
    /// The `filename` attribute.
    pub uri: String,
    /// The `scale` attribute (1 1 1 when absent).
    pub scale: Vector3<f64>,
    /// link ← mesh (the collision `<origin>`).
    pub origin: Isometry3<f64>,
}

/// Where mesh URIs are looked for. A `package://NAME/REST` URI is
/// `ROOT/NAME/REST`, `ROOT/share/NAME/REST` (an installed ROS 2 package) or,
/// when `ROOT` is itself named `NAME`, `ROOT/REST`, for the first root that
/// has the file, roots taken in this order:
///
/// 1. [`MeshSearch::roots`] (a stack's `[robot] package_path`);
/// 2. the entries of `PRIOSTACK_PACKAGE_PATH`, then of `ROS_PACKAGE_PATH`
///    (`:`-separated, as ROS 1 and colcon set them);
/// 3. the URDF's own directory and each of its ancestors (a URDF inside its
///    description package finds that package and its siblings).
///
/// `file:///abs` is that absolute path; any other filename without a scheme is
/// relative to the URDF's directory. Other schemes (`http://`, …) are refused:
/// nothing is fetched.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshSearch {
    /// Searched before the environment and the URDF's directories.
    pub roots: Vec<PathBuf>,
}

impl MeshSearch {
    /// A search that tries `roots` first.
    pub fn new(roots: Vec<PathBuf>) -> MeshSearch {
        MeshSearch { roots }
    }

    /// Every root, in search order, for a URDF in `urdf_dir`.
    pub fn all_roots(&self, urdf_dir: Option<&Path>) -> Vec<PathBuf> {
        let mut roots = self.roots.clone();
        for var in ["PRIOSTACK_PACKAGE_PATH", "ROS_PACKAGE_PATH"] {
            if let Some(v) = std::env::var_os(var) {
                roots.extend(std::env::split_paths(&v).filter(|p| !p.as_os_str().is_empty()));
            }
        }
        if let Some(dir) = urdf_dir {
            roots.extend(dir.ancestors().map(Path::to_path_buf));
        }
        roots
    }

    /// The file `uri` names, for a URDF in `urdf_dir` (`None`: given as a
    /// string, so relative names have no base).
    pub fn resolve(&self, uri: &str, urdf_dir: Option<&Path>) -> Result<PathBuf, String> {
        if let Some(rest) = uri.strip_prefix("package://") {
            let (package, inner) = rest
                .split_once('/')
                .ok_or_else(|| format!("`{uri}` names no file inside package"))?;
            if package.is_empty() || inner.is_empty() {
                return Err(format!("`{uri}` names no package or no file"));
            }
            let roots = self.all_roots(urdf_dir);
            for root in &roots {
                let mut candidates = vec![root.join(package).join(inner)];
                candidates.push(root.join("share").join(package).join(inner));
                if root.file_name().is_some_and(|n| n == package) {
                    candidates.push(root.join(inner));
                }
                if let Some(found) = candidates.into_iter().find(|c| c.is_file()) {
                    return Ok(found);
                }
            }
            let searched = roots
                .iter()
                .map(|r| r.display().to_string())
                .collect::<Vec<_>>()
                .join(", ");
            return Err(format!(
                "package `{package}` has no file `{inner}` in any of: {searched} (add the \
                 directory holding `{package}` to the stack's [robot] package_path or to \
                 ROS_PACKAGE_PATH)"
            ));
        }
        let path = if let Some(rest) = uri.strip_prefix("file://") {
            PathBuf::from(rest)
        } else if let Some((scheme, _)) = uri.split_once("://") {
            return Err(format!(
                "`{scheme}://` URIs are not fetched (package://, file:// and paths only)"
            ));
        } else {
            PathBuf::from(uri)
        };
        let path = match (path.is_absolute(), urdf_dir) {
            (true, _) => path,
            (false, Some(dir)) => dir.join(path),
            (false, None) => {
                return Err(format!(
                    "relative mesh `{uri}` in a URDF given as text has no directory to be relative to"
                ));
            }
        };
        if path.is_file() {
            Ok(path)
        } else {
            Err(format!("`{}` does not exist", path.display()))
        }
    }
}

/// The vertices of the mesh file at `path`, in its own frame, metres before
/// `scale`. STL (binary and ASCII), OBJ and COLLADA, as `mesh-loader` reads
/// them (for COLLADA: geometry in its `<unit>`, node transforms applied,
/// `up_axis` ignored).
pub fn mesh_vertices(path: &Path) -> Result<Vec<Point3<f64>>, String> {
    let size = std::fs::metadata(path)
        .map_err(|e| format!("cannot read `{}`: {e}", path.display()))?
        .len();
    if size > MESH_MAX_BYTES {
        return Err(format!(
            "`{}` is {size} bytes, more than the {MESH_MAX_BYTES} a mesh may have",
            path.display()
        ));
    }
    let bytes =
        std::fs::read(path).map_err(|e| format!("cannot read `{}`: {e}", path.display()))?;
    let loader = mesh_loader::Loader::default().merge_meshes(true);
    // A parser is third-party code reading untrusted bytes: a panic in it is
    // this file's error, not the controller's end.
    let scene = std::panic::catch_unwind(|| loader.load_from_slice(&bytes, path))
        .map_err(|_| format!("`{}`: the mesh parser failed on this file", path.display()))?
        .map_err(|e| format!("`{}` is not a readable mesh: {e}", path.display()))?;
    Ok(scene
        .meshes
        .iter()
        .flat_map(|m| m.vertices.iter())
        .map(|v| Point3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
        .collect())
}

impl RobotModel {
    /// The collision meshes of the model's links, as the URDF names them.
    pub fn collision_meshes(&self) -> &[MeshRef] {
        &self.meshes
    }

    /// The URDF's directory (`None` for a model built from a string).
    pub fn urdf_dir(&self) -> Option<&Path> {
        self.urdf_dir.as_deref()
    }

    /// The robot's collision geometry: its capsules, its boxes and the
    /// convex hull of every collision mesh (found through `search`). A mesh
    /// that cannot be found, read or hulled is an error naming the URDF, the
    /// link, the `<collision>` and the cause.
    pub fn body(&self, search: &MeshSearch) -> Result<Body, RobotError> {
        let mut hulls = self.boxes.clone();
        for m in &self.meshes {
            let bad = |reason: String| RobotError::BadGeometry {
                path: self.source.clone(),
                link: self.link_names[m.link].clone(),
                index: m.index,
                reason: format!("mesh `{}`: {reason}", m.uri),
            };
            let file = search.resolve(&m.uri, self.urdf_dir()).map_err(bad)?;
            let points: Vec<Point3<f64>> = mesh_vertices(&file)
                .map_err(bad)?
                .into_iter()
                .map(|p| m.origin * Point3::from(p.coords.component_mul(&m.scale)))
                .collect();
            hulls.push(
                ConvexHull::from_points(m.link, &points)
                    .map_err(|e| bad(format!("`{}`: {e}", file.display())))?,
            );
        }
        Ok(Body {
            capsules: self.capsules.clone(),
            hulls,
        })
    }
}
