//! Kinematics cost: all link frames (FK), the end-effector position Jacobian and
//! 12 point Jacobians (the contact and obstacle rows of a busy cycle), against
//! a naive nalgebra modified-DH product with a freshly allocated Jacobian, the
//! way a lab would first write it. Both give the same TCP position and
//! Jacobian (checked before timing).
//!
//! Run with `cargo bench -p priostack-engine --bench kinematics`.

use std::f64::consts::FRAC_PI_2;
use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, Matrix4, Vector3};
use priostack_robot::{Kinematics, RobotModel};

const Q: [f64; 7] = [0.1, -0.6, 0.2, -2.1, 0.15, 1.7, 0.5];

/// Franka's modified-DH table (a, d, α) then the flange, hand and TCP offsets.
const DH: [(f64, f64, f64); 7] = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -FRAC_PI_2),
    (0.0, 0.316, FRAC_PI_2),
    (0.0825, 0.0, FRAC_PI_2),
    (-0.0825, 0.384, -FRAC_PI_2),
    (0.0, 0.0, FRAC_PI_2),
    (0.088, 0.0, FRAC_PI_2),
];

fn rot_x(a: f64) -> Matrix4<f64> {
    let (s, c) = a.sin_cos();
    Matrix4::new(
        1.0, 0.0, 0.0, 0.0, 0.0, c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0,
    )
}
fn rot_z(a: f64) -> Matrix4<f64> {
    let (s, c) = a.sin_cos();
    Matrix4::new(
        c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    )
}
fn trans(x: f64, y: f64, z: f64) -> Matrix4<f64> {
    Matrix4::new_translation(&Vector3::new(x, y, z))
}

/// Naive FK + TCP position Jacobian: 4×4 products per joint, a heap Jacobian.
fn naive(q: &[f64; 7]) -> (Vector3<f64>, DMatrix<f64>) {
    let mut t = Matrix4::identity();
    let mut frames = Vec::with_capacity(7);
    for (i, &(a, d, alpha)) in DH.iter().enumerate() {
        t *= rot_x(alpha) * trans(a, 0.0, 0.0) * rot_z(q[i]) * trans(0.0, 0.0, d);
        frames.push(t);
    }
    let tcp: Matrix4<f64> =
        t * trans(0.0, 0.0, 0.107) * rot_z(-std::f64::consts::FRAC_PI_4) * trans(0.0, 0.0, 0.1034);
    let p = tcp.fixed_view::<3, 1>(0, 3).into_owned();
    let mut j = DMatrix::zeros(3, 7);
    for (i, f) in frames.iter().enumerate() {
        let z = f.fixed_view::<3, 1>(0, 2).into_owned();
        let o = f.fixed_view::<3, 1>(0, 3).into_owned();
        j.set_column(i, &z.cross(&(p - o)));
    }
    (p, j)
}

fn model() -> RobotModel {
    let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/robots/panda.urdf");
    RobotModel::from_urdf_file(&urdf, "panda_link0", "panda_tcp").expect("panda urdf")
}

/// 12 (link, point in link frame) pairs spread over the arm.
fn points(model: &RobotModel) -> Vec<(usize, Vector3<f64>)> {
    (0..12)
        .map(|k| {
            let link = model
                .link_index(&format!("panda_link{}", 2 + k % 6))
                .unwrap();
            (link, Vector3::new(0.05, 0.01 * k as f64, -0.1))
        })
        .collect()
}

fn kinematics(c: &mut Criterion) {
    let model = model();
    let mut kin = Kinematics::new(&model);
    let n = model.dof();
    let tip = model.tip();
    let mut jac = vec![0.0; 3 * n];
    let pts = points(&model);

    // Same TCP and Jacobian as the naive chain, so the comparison is like for like.
    kin.update(&model, &Q);
    let p = kin.frame(tip).translation.vector;
    kin.point_jacobian(&model, tip, &p, &mut jac, n, 1);
    let (pn, jn) = naive(&Q);
    assert!((p - pn).norm() < 1e-12, "TCP {p} vs naive {pn}");
    for r in 0..3 {
        for col in 0..n {
            assert!(
                (jac[r * n + col] - jn[(r, col)]).abs() < 1e-12,
                "J[{r},{col}]"
            );
        }
    }

    let mut g = c.benchmark_group("kinematics");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500))
        .sample_size(40);
    g.bench_function("fk_all_frames", |b| {
        b.iter(|| {
            kin.update(&model, black_box(&Q));
            black_box(kin.frame(tip).translation.x)
        })
    });
    g.bench_function("fk_ee_jacobian", |b| {
        b.iter(|| {
            kin.update(&model, black_box(&Q));
            let p = kin.frame(tip).translation.vector;
            kin.point_jacobian(&model, tip, &p, &mut jac, n, 1);
            black_box(jac[0])
        })
    });
    g.bench_function("fk_ee_12_point_jacobians", |b| {
        let mut out = vec![0.0; 3 * n];
        b.iter(|| {
            kin.update(&model, black_box(&Q));
            let p = kin.frame(tip).translation.vector;
            kin.point_jacobian(&model, tip, &p, &mut jac, n, 1);
            for (link, local) in &pts {
                let world = kin.frame(*link) * nalgebra::Point3::from(*local);
                kin.point_jacobian(&model, *link, &world.coords, &mut out, n, 1);
            }
            black_box(out[0] + jac[0])
        })
    });
    g.bench_function("naive_dh_ee_jacobian", |b| {
        b.iter(|| black_box(naive(black_box(&Q))))
    });
    g.finish();
}

criterion_group!(benches, kinematics);
criterion_main!(benches);
