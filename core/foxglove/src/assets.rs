//! The files a viewer may fetch from the live server: exactly the meshes the
//! stack's URDF names, resolved the way the robot model resolves them
//! (`core/robot/src/meshes.rs`). Nothing else on the disk is served.

use priostack_engine::robot::MeshSearch;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// URI → file, for the URDF's `filename` attributes that resolve.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Assets {
    files: BTreeMap<String, PathBuf>,
}

impl Assets {
    /// The URDF's text and its meshes; `None` when the file cannot be read
    /// (the view then has no `/robot_description`, nothing else changes).
    pub fn of_urdf(urdf: &Path, package_path: &[PathBuf]) -> Option<(String, Assets)> {
        let text = std::fs::read_to_string(urdf).ok()?;
        let search = MeshSearch::new(package_path.to_vec());
        let dir = urdf.parent();
        let files = filenames(&text)
            .filter_map(|uri| {
                let path = search.resolve(uri, dir).ok()?;
                path.is_file().then(|| (uri.to_owned(), path))
            })
            .collect();
        Some((text, Assets { files }))
    }

    /// The bytes of `uri`, if it is one of the URDF's meshes.
    pub fn fetch(&self, uri: &str) -> Result<Vec<u8>, String> {
        let path = self
            .files
            .get(uri)
            .ok_or_else(|| format!("{uri}: not a mesh of the stack's URDF"))?;
        std::fs::read(path).map_err(|e| format!("{uri}: {}: {e}", path.display()))
    }

    /// The URIs served.
    pub fn uris(&self) -> impl Iterator<Item = &str> {
        self.files.keys().map(String::as_str)
    }
}

/// Every `filename="…"` (or `'…'`) attribute value of a URDF.
fn filenames(urdf: &str) -> impl Iterator<Item = &str> {
    urdf.match_indices("filename=")
        .filter_map(move |(at, key)| {
            let rest = &urdf[at + key.len()..];
            let quote = rest.chars().next().filter(|c| *c == '"' || *c == '\'')?;
            let rest = &rest[1..];
            rest.find(quote).map(|end| &rest[..end])
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_panda_urdf_serves_its_meshes_and_nothing_else() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let (text, assets) = Assets::of_urdf(&root.join("configs/robots/panda.urdf"), &[]).unwrap();
        assert!(text.contains("panda_link0"));
        let uri = "package://franka_description/meshes/collision/link0.stl";
        assert!(
            assets.uris().any(|u| u == uri),
            "{:?}",
            assets.uris().collect::<Vec<_>>()
        );
        let stl = assets.fetch(uri).unwrap();
        let on_disk = std::fs::read(
            root.join("configs/robots/franka_description/meshes/collision/link0.stl"),
        )
        .unwrap();
        assert_eq!(stl, on_disk);
        // A path the URDF does not name is refused, even one that exists.
        let err = assets
            .fetch("package://franka_description/../panda.urdf")
            .unwrap_err();
        assert!(err.contains("not a mesh of the stack's URDF"), "{err}");
        assert!(assets.fetch("file:///etc/passwd").is_err());
    }

    #[test]
    fn filename_attributes_are_found_with_either_quote() {
        let urdf =
            r#"<mesh filename="a.stl"/><mesh filename='b.obj' scale="1 1 1"/><x filename=c/>"#;
        assert_eq!(filenames(urdf).collect::<Vec<_>>(), ["a.stl", "b.obj"]);
    }
}
