//! Calibration file tests: valid fixtures load, every rule has its error
//! with the right position.

use super::*;
use crate::CalibrationFile;
use crate::test_support::{fixture, links};
use nalgebra::Vector3;

const HEADER: &str = "[skin]\nname = \"t\"\nbaseline = 10000\nmin_raw = 1000\nmax_raw = 35000\n";

fn skin(body: &str) -> Result<SkinCalibration> {
    SkinCalibration::from_str(&format!("{HEADER}{body}"), Path::new("mem.toml"), &links)
}

#[test]
fn valid_skin_fixture_loads() {
    let c = SkinCalibration::load(&fixture("valid-skin.toml"), &links).unwrap();
    assert_eq!(c.name(), "test_skin");
    assert_eq!(c.len(), 13);
    assert_eq!(c.patches().len(), 2);
    assert_eq!(c.patches()[0].link, 5);
    assert_eq!(c.patches()[0].taxels, 0..9);
    assert_eq!(c.patches()[1].link, 8);
    assert_eq!(c.patches()[1].taxels, 9..13);
    assert_eq!(c.neighbours(4), &[1, 3, 5, 7]);
    // Cross-link neighbour at the patch boundary.
    assert_eq!(c.neighbours(2), &[1, 5, 9]);
    assert_eq!(c.neighbours(9), &[2, 10, 11]);
    for t in c.taxels() {
        assert!((t.normal.norm() - 1.0).abs() < 1e-12);
    }
    assert_eq!(c.pitch(), Some(0.0075));
}

#[test]
fn invalid_skin_fixture_names_line_and_taxel() {
    let e = SkinCalibration::load(&fixture("invalid-skin.toml"), &links).unwrap_err();
    let msg = e.to_string();
    // Taxel 1 lists 2 but taxel 2 does not list 1; the list is on line 11.
    assert!(
        matches!(&e, CalibrationError::Taxel { id: 1, at, .. } if at.line == 11),
        "{msg}"
    );
    assert!(msg.contains("invalid-skin.toml:11:"), "{msg}");
    assert!(msg.contains("symmetric"), "{msg}");
}

#[test]
fn skin_errors() {
    let t0 = "{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }";
    // Unknown link, with line:column of the link value.
    let e = skin(&format!(
        "[[patch]]\nname = \"p\"\nlink = \"nope\"\ntaxels = [{t0}]\n"
    ))
    .unwrap_err();
    assert_eq!(
        e.to_string(),
        "mem.toml:8:8: patch 'p': unknown link 'nope'"
    );
    // Ids must start at 0.
    let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 1, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }]\n").unwrap_err();
    assert!(matches!(e, CalibrationError::Taxel { id: 1, .. }), "{e}");
    assert!(e.to_string().contains("expected id 0"), "{e}");
    // Non-unit normal.
    let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.1] }]\n").unwrap_err();
    assert!(e.to_string().contains("normal has length"), "{e}");
    // Nearly-unit normal is accepted and renormalised.
    let c = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.7071, 0.7071, 0.0] }]\n").unwrap();
    assert!((c.taxels()[0].normal.norm() - 1.0).abs() < 1e-15);
    // Neighbour out of range.
    let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0], neighbours = [3] }]\n").unwrap_err();
    assert!(e.to_string().contains("out of range"), "{e}");
    // Self neighbour.
    let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0], neighbours = [0] }]\n").unwrap_err();
    assert!(e.to_string().contains("itself"), "{e}");
    // Unknown key, with position.
    let e = skin("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ncolour = 1\n").unwrap_err();
    assert!(matches!(e, CalibrationError::Parse { .. }), "{e}");
    assert!(e.to_string().starts_with("mem.toml:9:"), "{e}");
    assert!(e.to_string().contains("colour"), "{e}");
    // Baseline outside the range.
    let e = SkinCalibration::from_str(
        "[skin]\nname = \"t\"\nbaseline = 500\nmin_raw = 1000\nmax_raw = 35000\n",
        Path::new("mem.toml"),
        &links,
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("mem.toml:3:12: baseline"), "{e}");
    // Baseline not a u16.
    let e = SkinCalibration::from_str(
        "[skin]\nname = \"t\"\nbaseline = 70000\nmin_raw = 1000\nmax_raw = 35000\n",
        Path::new("mem.toml"),
        &links,
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("mem.toml:3:"), "{e}");
}

#[test]
fn valid_tof_fixture_loads() {
    let c = TofCalibration::load(&fixture("valid-tof.toml"), &links).unwrap();
    let s = c.sensors();
    assert_eq!(s.len(), 2);
    assert_eq!((s[0].zones, s[1].zones), (8, 4));
    assert_eq!(
        (s[0].fov_deg, s[0].max_range, s[0].rate_hz),
        (45.0, 4.0, 15.0)
    );
    assert_eq!(s[1].rate_hz, 60.0);
    assert_eq!(c.total_zones(), 64 + 16);
    assert_eq!(c.zone_offset(1), 64);
    assert_eq!(s[0].link, 3);
    // Sensor 1: rpy = (0, π/2, 0): its viewing axis z is the link's +x.
    let z = s[1].pose.rotation * Vector3::z();
    assert!((z - Vector3::x()).norm() < 1e-12, "{z}");
}

#[test]
fn rpy_convention_is_urdf() {
    // R = Rz(y)·Ry(p)·Rx(r), checked on basis vectors: roll π/2 then yaw π/2.
    let r = rotation_from_rpy([
        std::f64::consts::FRAC_PI_2,
        0.0,
        std::f64::consts::FRAC_PI_2,
    ]);
    // Rx(π/2) y = z; Rz(π/2) z = z.
    assert!((r * Vector3::y() - Vector3::z()).norm() < 1e-12);
    // Rx(π/2) x = x; Rz(π/2) x = y.
    assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-12);
}

#[test]
fn tof_errors() {
    let f = |body: &str| TofCalibration::from_str(body, Path::new("s.toml"), &links);
    let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link9\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n").unwrap_err();
    assert_eq!(
        e.to_string(),
        "s.toml:3:8: sensor 'a': unknown link 'panda_link9'"
    );
    let e = f("[defaults]\nzones = 0\n[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("s.toml:2:9: sensor 'a': zones = 0"),
        "{e}"
    );
    let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\nfov_deg = 200.0\n").unwrap_err();
    assert!(e.to_string().contains("fov_deg"), "{e}");
    let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n").unwrap_err();
    assert!(e.to_string().starts_with("s.toml:4:"), "{e}");
    let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\nmode = 1\n").unwrap_err();
    assert!(e.to_string().contains("mode"), "{e}");
    let e = f("[defaults]\nzones = 8\n").unwrap_err();
    assert!(e.to_string().contains("no [[tof]]"), "{e}");
    let e = f("[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n[[tof]]\nname = \"a\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\n").unwrap_err();
    assert!(
        e.to_string()
            .starts_with("s.toml:7:8: sensor 'a': duplicate"),
        "{e}"
    );
}

#[test]
fn errors_after_a_non_ascii_comment_point_where_an_editor_shows_them() {
    // Skin: the bad normal is on the line after a comment full of multi-byte
    // characters; the column counts characters.
    let body = "# Ünïcödé — ✓ “taxels”\n[[patch]]\nname = \"p\"\nlink = \"panda_link5\"\ntaxels = [{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 2.0] }]\n";
    let text = format!("{HEADER}{body}");
    let e = skin(body).unwrap_err();
    let line = text.lines().position(|l| l.starts_with("taxels")).unwrap() + 1;
    let col = text
        .lines()
        .nth(line - 1)
        .unwrap()
        .find("[0.0, 0.0, 2.0]")
        .unwrap()
        + 1;
    assert!(
        matches!(&e, CalibrationError::Taxel { at, .. } if (at.line, at.column) == (line, col)),
        "{e}"
    );
    // ToF: the same for a sensor's bad field of view.
    let text = "# Ünïcödé — ✓\n[[tof]]\nname = \"s\"\nlink = \"panda_link3\"\nposition = [0.0, 0.0, 0.0]\nrpy = [0.0, 0.0, 0.0]\nfov_deg = 200.0\n";
    let e = TofCalibration::from_str(text, Path::new("t.toml"), &links).unwrap_err();
    assert!(
        matches!(&e, CalibrationError::Sensor { at, .. } if (at.line, at.column) == (7, 11)),
        "{e}"
    );
}

#[test]
fn the_skin_declares_its_physical_scale_or_is_refused_where_it_says_nonsense() {
    let t0 = "{ id = 0, position = [0.0, 0.0, 0.0], normal = [0.0, 0.0, 1.0] }";
    let patch = format!("[[patch]]\nname = \"p\"\nlink = \"panda_hand\"\ntaxels = [{t0}]\n");
    let scaled = |v: &str| {
        SkinCalibration::from_str(
            &format!("{HEADER}counts_per_newton = {v}\n{patch}"),
            Path::new("mem.toml"),
            &links,
        )
    };
    assert_eq!(scaled("250.0").unwrap().counts_per_newton(), Some(250.0));
    assert_eq!(skin(&patch).unwrap().counts_per_newton(), None);
    for bad in ["0.0", "-3.0", "nan", "inf"] {
        let e = scaled(bad).unwrap_err().to_string();
        assert!(
            e.starts_with("mem.toml:6:21: ") && e.contains("counts_per_newton must be"),
            "{bad}: {e}"
        );
    }
}
