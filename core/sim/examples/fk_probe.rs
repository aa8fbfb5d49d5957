//! Prints link origins for candidate start poses (scene design aid).
use nalgebra::Point3;
use priostack_engine::robot::{Kinematics, RobotModel};

fn main() {
    let m = RobotModel::from_urdf_file(
        "configs/robots/panda.urdf".as_ref(),
        "panda_link0",
        "panda_tcp",
    )
    .unwrap();
    let mut k = Kinematics::new(&m);
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    k.update(&m, &args);
    for (i, n) in m.link_names().iter().enumerate() {
        let f = k.frames()[i];
        let extra = match n.as_str() {
            "panda_link5" => format!(
                " forearm mid {:?}",
                (f * Point3::new(0.0, 0.0, -0.26)).coords.as_slice()
            ),
            "panda_link3" => format!(
                " ring {:?}",
                (f * Point3::new(0.0, 0.0, -0.07)).coords.as_slice()
            ),
            _ => String::new(),
        };
        println!(
            "{n:14} {:7.3} {:7.3} {:7.3}{extra}",
            f.translation.x, f.translation.y, f.translation.z
        );
    }
}
