//! The scene file: compliant box obstacles, the task's waypoints and the arm's
//! start configurations (one TOML file per experiment, data only).
//!
//! ```toml
//! [[box]]
//! name = "left"
//! center = [0.45, 0.35, 0.35]     # base frame, metres
//! half_extents = [0.1, 0.05, 0.3]
//! rpy = [0.0, 0.0, 0.0]           # optional, radians (roll about x, then pitch y, then yaw z)
//! stiffness = 1000.0              # optional, N/m felt by each taxel per metre of penetration
//!
//! [[waypoint]]
//! name = "A"
//! position = [0.5, 0.0, 0.3]
//!
//! [[start]]
//! name = "right"
//! q = [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]
//! ```

use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::Spanned;

/// Default box stiffness (N/m per taxel) when a box does not give one.
pub const DEFAULT_STIFFNESS: f64 = 1000.0;

/// One compliant box obstacle.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneBox {
    /// Name, for messages and plots.
    pub name: String,
    /// Centre in the robot base frame, metres.
    pub center: [f64; 3],
    /// Half side lengths along the box's own axes, metres.
    pub half_extents: [f64; 3],
    /// Orientation (roll, pitch, yaw), radians, applied as Rz(yaw)·Ry(pitch)·Rx(roll).
    pub rpy: [f64; 3],
    /// Force per taxel per metre of penetration, N/m.
    pub stiffness: f64,
}

impl SceneBox {
    /// A box lying beyond the point `p` along the direction `n`, its near face
    /// perpendicular to `n` and `gap` past `p` (a negative gap makes the box
    /// penetrate `-gap` through `p`), with the default stiffness. Handy for
    /// scenes built in code, for example to press a box on a given taxel.
    pub fn facing(
        name: &str,
        p: nalgebra::Point3<f64>,
        n: nalgebra::Vector3<f64>,
        gap: f64,
        half: [f64; 3],
    ) -> SceneBox {
        use nalgebra::{Matrix3, Rotation3, Vector3};
        let n = n.normalize();
        let helper = if n.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let x = (helper - n * helper.dot(&n)).normalize();
        let y = n.cross(&x);
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, n]));
        let (roll, pitch, yaw) = r.euler_angles();
        let c = p + n * (gap + half[2]);
        SceneBox {
            name: name.into(),
            center: [c.x, c.y, c.z],
            half_extents: half,
            rpy: [roll, pitch, yaw],
            stiffness: DEFAULT_STIFFNESS,
        }
    }
}

/// A named joint configuration the arm can start from.
#[derive(Clone, Debug, PartialEq)]
pub struct StartPose {
    /// Name, e.g. "right".
    pub name: String,
    /// Joint positions, radians.
    pub q: Vec<f64>,
}

/// A loaded scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Obstacles.
    pub boxes: Vec<SceneBox>,
    /// Task waypoints in file order: (position in the base frame, name).
    pub waypoints: Vec<([f64; 3], String)>,
    /// Start configurations in file order.
    pub starts: Vec<StartPose>,
    /// The file this scene came from.
    pub path: PathBuf,
}

/// Why a scene file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{path}: cannot read scene file: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for the scene schema, or a value is out of range.
    #[error("{at}: {message}")]
    Invalid {
        /// Where in the file.
        at: Location,
        /// What is wrong.
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    #[serde(default, rename = "box")]
    boxes: Vec<RawBox>,
    #[serde(default, rename = "waypoint")]
    waypoints: Vec<RawWaypoint>,
    #[serde(default, rename = "start")]
    starts: Vec<RawStart>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    name: Spanned<String>,
    center: Spanned<[f64; 3]>,
    half_extents: Spanned<[f64; 3]>,
    #[serde(default)]
    rpy: Option<Spanned<[f64; 3]>>,
    #[serde(default)]
    stiffness: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWaypoint {
    name: Spanned<String>,
    position: Spanned<[f64; 3]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStart {
    name: Spanned<String>,
    q: Spanned<Vec<f64>>,
}

use priostack_location::Location;

impl Scene {
    /// Load and validate a scene file.
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Scene::parse(&text, path)
    }

    /// Parse scene text; `path` is used for messages and stored in the scene.
    pub fn parse(text: &str, path: &Path) -> Result<Scene, SceneError> {
        let invalid = |span: Range<usize>, message: String| SceneError::Invalid {
            at: Location::at(path, text, span.start),
            message,
        };
        let raw: RawScene = toml::from_str(text)
            .map_err(|e| invalid(e.span().unwrap_or(0..0), e.message().trim_end().to_string()))?;

        let finite3 = |v: &Spanned<[f64; 3]>, what: &str, owner: &str| {
            if v.get_ref().iter().all(|x| x.is_finite()) {
                Ok(*v.get_ref())
            } else {
                Err(invalid(
                    v.span(),
                    format!("{owner}: {what} must be finite, got {:?}", v.get_ref()),
                ))
            }
        };
        let mut names: Vec<&str> = Vec::new();
        let mut boxes = Vec::with_capacity(raw.boxes.len());
        for b in &raw.boxes {
            let name = b.name.get_ref();
            let owner = format!("box \"{name}\"");
            if names.contains(&name.as_str()) {
                return Err(invalid(
                    b.name.span(),
                    format!("duplicate box name \"{name}\""),
                ));
            }
            names.push(name);
            let center = finite3(&b.center, "center", &owner)?;
            let half_extents = finite3(&b.half_extents, "half_extents", &owner)?;
            if half_extents.iter().any(|&h| h <= 0.0) {
                return Err(invalid(
                    b.half_extents.span(),
                    format!("{owner}: half_extents must be > 0, got {half_extents:?}"),
                ));
            }
            let rpy = match &b.rpy {
                Some(r) => finite3(r, "rpy", &owner)?,
                None => [0.0; 3],
            };
            let stiffness = match &b.stiffness {
                Some(s) if !(s.get_ref().is_finite() && *s.get_ref() > 0.0) => {
                    return Err(invalid(
                        s.span(),
                        format!(
                            "{owner}: stiffness must be a finite value > 0 N/m, got {}",
                            s.get_ref()
                        ),
                    ));
                }
                Some(s) => *s.get_ref(),
                None => DEFAULT_STIFFNESS,
            };
            boxes.push(SceneBox {
                name: name.clone(),
                center,
                half_extents,
                rpy,
                stiffness,
            });
        }
        let mut waypoints = Vec::with_capacity(raw.waypoints.len());
        for w in &raw.waypoints {
            let name = w.name.get_ref();
            if waypoints
                .iter()
                .any(|(_, n): &([f64; 3], String)| n == name)
            {
                return Err(invalid(
                    w.name.span(),
                    format!("duplicate waypoint name \"{name}\""),
                ));
            }
            let p = finite3(&w.position, "position", &format!("waypoint \"{name}\""))?;
            waypoints.push((p, name.clone()));
        }
        let mut starts: Vec<StartPose> = Vec::with_capacity(raw.starts.len());
        for s in &raw.starts {
            let name = s.name.get_ref();
            if starts.iter().any(|p| &p.name == name) {
                return Err(invalid(
                    s.name.span(),
                    format!("duplicate start name \"{name}\""),
                ));
            }
            let q = s.q.get_ref();
            if q.is_empty() || q.iter().any(|x| !x.is_finite()) {
                return Err(invalid(
                    s.q.span(),
                    format!("start \"{name}\": q must be a non-empty list of finite radians"),
                ));
            }
            starts.push(StartPose {
                name: name.clone(),
                q: q.clone(),
            });
        }
        Ok(Scene {
            boxes,
            waypoints,
            starts,
            path: path.to_path_buf(),
        })
    }

    /// The waypoint called `name`, if any.
    pub fn waypoint(&self, name: &str) -> Option<[f64; 3]> {
        self.waypoints
            .iter()
            .find(|(_, n)| n == name)
            .map(|(p, _)| *p)
    }

    /// Index of the start pose called `name`, if any.
    pub fn start_index(&self, name: &str) -> Option<usize> {
        self.starts.iter().position(|s| s.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scene, SceneError> {
        Scene::parse(text, Path::new("test.toml"))
    }

    fn err_at(text: &str) -> (usize, usize, String) {
        match parse(text) {
            Err(SceneError::Invalid { at, message }) => (at.line, at.column, message),
            other => panic!("expected an Invalid error, got {other:?}"),
        }
    }

    #[test]
    fn an_error_after_a_non_ascii_comment_points_where_an_editor_shows_it() {
        // Multi-byte characters before the error: the old scene loader sliced
        // the text at a byte offset inside one of them.
        let text = "# Ünïcödé — ✓ “boxes” ✓✓✓\n[[box]]\nname = \"é\"\ncenter = [0, 0, 0]\nhalf_extents = [0.1, -0.2, 0.3]\n";
        let (line, column, message) = err_at(text);
        assert_eq!((line, column), (5, 16), "{message}");
    }

    #[test]
    fn parses_boxes_waypoints_starts_in_order() {
        let s = parse(
            "[[box]]\nname = \"a\"\ncenter = [1, 2, 3]\nhalf_extents = [0.1, 0.2, 0.3]\n\
             [[box]]\nname = \"b\"\ncenter = [0, 0, 0]\nhalf_extents = [1, 1, 1]\nrpy = [0, 0, 1.5]\nstiffness = 50.0\n\
             [[waypoint]]\nname = \"B\"\nposition = [1, 0, 0]\n[[waypoint]]\nname = \"A\"\nposition = [0, 1, 0]\n\
             [[start]]\nname = \"s\"\nq = [0.1, 0.2]\n",
        )
        .unwrap();
        assert_eq!(s.boxes.len(), 2);
        assert_eq!(s.boxes[0].stiffness, DEFAULT_STIFFNESS);
        assert_eq!(s.boxes[0].rpy, [0.0; 3]);
        assert_eq!(s.boxes[1].rpy, [0.0, 0.0, 1.5]);
        assert_eq!(s.boxes[1].stiffness, 50.0);
        assert_eq!(s.waypoints[0].1, "B");
        assert_eq!(s.waypoint("A"), Some([0.0, 1.0, 0.0]));
        assert_eq!(s.starts[0].q, vec![0.1, 0.2]);
        assert_eq!(s.start_index("s"), Some(0));
    }

    #[test]
    fn unknown_key_reports_line_and_column() {
        let (line, col, msg) = err_at(
            "[[box]]\nname = \"a\"\ncenter = [1, 2, 3]\nhalf_extents = [1, 1, 1]\n  colour = 3\n",
        );
        assert_eq!((line, col), (5, 3), "{msg}");
        assert!(msg.contains("colour"), "{msg}");
    }

    #[test]
    fn bad_values_report_line_and_column() {
        let (line, col, msg) =
            err_at("[[box]]\nname = \"a\"\ncenter = [1, 2, 3]\nhalf_extents = [1, -1, 1]\n");
        assert_eq!((line, col), (4, 16), "{msg}");
        assert!(msg.contains("box \"a\""), "{msg}");
        let (line, _, msg) = err_at(
            "[[box]]\nname = \"a\"\ncenter = [1, 2, 3]\nhalf_extents = [1, 1, 1]\nstiffness = 0.0\n",
        );
        assert_eq!(line, 5, "{msg}");
        let (line, _, msg) = err_at("[[start]]\nname = \"s\"\nq = []\n");
        assert_eq!(line, 3, "{msg}");
        let (line, _, msg) = err_at("[[waypoint]]\nname = \"A\"\nposition = [1, 2]\n");
        assert_eq!(line, 3, "{msg}");
        let (line, _, msg) = err_at(
            "[[waypoint]]\nname = \"A\"\nposition = [1, 2, 3]\n[[waypoint]]\nname = \"A\"\nposition = [1, 2, 3]\n",
        );
        assert_eq!(line, 5, "{msg}");
        assert!(msg.contains("duplicate"), "{msg}");
    }

    #[test]
    fn missing_file_names_the_path() {
        let e = Scene::load(Path::new("/nonexistent/scene.toml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/scene.toml"));
    }
}

/// A scene given to a simulated run whose waypoints are not the ones a task
/// of the stack visits (the run would visit one file's waypoints among
/// another file's boxes).
#[derive(Debug, thiserror::Error)]
#[error(
    "task `{task}` visits the waypoints of {named} (`waypoints = \"{spec}\"`), but the scene \
     {scene} {what}: point the task's `waypoints` at \"{scene}#{key}\" in a copy of the stack, \
     or leave out --scene"
)]
pub struct WaypointMismatch {
    /// The task.
    pub task: String,
    /// The file its `waypoints` names, resolved.
    pub named: PathBuf,
    /// Its `waypoints` parameter as written.
    pub spec: String,
    /// The scene file given.
    pub scene: PathBuf,
    /// The key inside the file.
    pub key: String,
    /// What differs.
    pub what: String,
}

impl Scene {
    /// The one rule between a scene given to a simulated run and the stack:
    /// every task parameter `waypoints = "FILE#KEY"` (the trajectory task's
    /// convention; an inline list is the task's own business) must name this
    /// scene's file, or a file whose `KEY` holds exactly what this scene's
    /// `KEY` holds (a scene with other clutter on the same path, like
    /// `panda_free.toml` for `pick_place.toml`). Waypoints are never swapped
    /// behind the stack's back: the stack file says what a run visits.
    pub fn check_waypoints_of(
        &self,
        stack: &priostack_engine::config::Stack,
    ) -> Result<(), Box<WaypointMismatch>> {
        let read = |p: &Path| -> Option<toml::Value> {
            let text = std::fs::read_to_string(p).ok()?;
            toml::from_str::<toml::Table>(&text)
                .ok()
                .map(toml::Value::Table)
        };
        let at = |v: &toml::Value, key: &str| -> Option<toml::Value> {
            key.split('.').try_fold(v, |v, part| v.get(part)).cloned()
        };
        let mine = read(&self.path);
        for task in &stack.tasks {
            let Some(toml::Value::String(spec)) = task.params.get("waypoints") else {
                continue;
            };
            let (file, key) = spec.split_once('#').unwrap_or((spec.as_str(), "waypoints"));
            let named = stack.dir.join(file);
            let same_file = match (named.canonicalize(), self.path.canonicalize()) {
                (Ok(a), Ok(b)) => a == b,
                _ => false,
            };
            if same_file {
                continue;
            }
            let theirs = read(&named).and_then(|v| at(&v, key));
            let ours = mine.as_ref().and_then(|v| at(v, key));
            let what = match (&ours, &theirs) {
                (Some(a), Some(b)) if a == b => continue,
                (None, _) => format!("has no `{key}`"),
                _ => format!("has other `{key}` entries"),
            };
            return Err(Box::new(WaypointMismatch {
                task: task.name.clone(),
                named,
                spec: spec.clone(),
                scene: self.path.clone(),
                key: key.to_string(),
                what,
            }));
        }
        Ok(())
    }
}

#[cfg(test)]
mod waypoint_rule {
    use super::*;
    use priostack_engine::config::Stack;

    fn repo(p: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(p)
    }

    #[test]
    fn a_scene_must_hold_the_waypoints_the_stack_visits() {
        let stack = Stack::load(&repo("configs/stacks/proxy_tact.toml")).unwrap();
        for ok in ["pick_place.toml", "panda_free.toml"] {
            let scene = Scene::load(&repo(&format!("configs/scenes/{ok}"))).unwrap();
            scene
                .check_waypoints_of(&stack)
                .unwrap_or_else(|e| panic!("{ok}: {e}"));
        }
        let ur5 = Scene::load(&repo("configs/scenes/ur5_pick_place.toml")).unwrap();
        let e = ur5.check_waypoints_of(&stack).unwrap_err();
        assert_eq!(
            (e.task.as_str(), e.key.as_str()),
            ("trajectory", "waypoint")
        );
        assert!(
            e.named.ends_with("pick_place.toml"),
            "{}",
            e.named.display()
        );

        // A scene file without the key at all, written next to the stack.
        let dir = std::env::temp_dir().join(format!("priostack-scene-rule-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bare = dir.join("bare.toml");
        std::fs::write(
            &bare,
            "[[start]]\nname = \"s\"\nq = [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]\n",
        )
        .unwrap();
        let e = Scene::load(&bare)
            .unwrap()
            .check_waypoints_of(&stack)
            .unwrap_err();
        assert!(e.to_string().contains("has no `waypoint`"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
