use super::*;
use crate::test_support;
use crate::{TOF_STATUS_NO_TARGET, TOF_STATUS_VALID, TOF_STATUS_VALID_LARGE_PULSE};
use nalgebra::{Translation3, UnitQuaternion};
use parry3d_f64::query::PointQuery;
use priostack_geometry::{Capsule, ConvexHull};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn calib() -> TofCalibration {
    test_support::tof()
}

/// link3: rotated +90° about z, at (0, 0, 1). Then s0 (link (0,0,0.1), no
/// rotation) is at base (0, 0, 1.1) and maps sensor (a, b, d) to base
/// (−b, a, 1.1 + d); s1 (link (0.3, 0, 0.6), looking along link +x) is at
/// base (0, 0.3, 1.6), looking along base +y.
fn frames() -> Vec<Isometry3<f64>> {
    let mut f = vec![Isometry3::identity(); 4];
    f[3] = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 1.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    );
    f
}

fn params(max_distance: f64, min_points: usize, margin: f64) -> TofParams {
    TofParams {
        max_distance,
        eps: 0.1,
        min_points,
        self_filter_margin: margin,
    }
}

/// An empty frame (80 zones, no target) to fill in.
fn empty() -> (Vec<u16>, Vec<u8>) {
    (vec![0; 80], vec![TOF_STATUS_NO_TARGET; 80])
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
}

#[test]
fn zone_geometry() {
    let t = 19.6875f64.to_radians().tan();
    assert!((t - 0.35779).abs() < 1e-4, "{t}");
    // A wall at 1 m reads 1 m in every zone: every point has z = 1.
    for i in 0..8 {
        for j in 0..8 {
            let p = zone_point(8, 45.0, i, j, 1.0);
            assert_eq!(p.z, 1.0);
            let u = zone_direction(8, 45.0, i, j);
            assert!((u.norm() - 1.0).abs() < 1e-15);
            assert!((u * (1.0 / u.z) - p).norm() < 1e-15);
        }
    }
    // Rows are x, columns y; corners at ±19.6875°.
    assert!((zone_point(8, 45.0, 0, 0, 1.0) - Vector3::new(-t, -t, 1.0)).norm() < 1e-15);
    assert!((zone_point(8, 45.0, 7, 7, 2.0) - Vector3::new(2.0 * t, 2.0 * t, 2.0)).norm() < 1e-15);
    assert!((zone_point(8, 45.0, 0, 7, 1.0) - Vector3::new(-t, t, 1.0)).norm() < 1e-15);
    // Inner zones at ±2.8125°; the 4×4 grid's corners at ±16.875°.
    let t0 = 2.8125f64.to_radians().tan();
    assert!((zone_point(8, 45.0, 4, 3, 1.0) - Vector3::new(t0, -t0, 1.0)).norm() < 1e-15);
    let t4 = 16.875f64.to_radians().tan();
    assert!((zone_point(4, 45.0, 3, 0, 1.0) - Vector3::new(t4, -t4, 1.0)).norm() < 1e-15);
}

#[test]
fn wall_through_the_pipeline() {
    let c = calib();
    let mut ex = ObstacleExtractor::new(&c, params(10.0, 3, 0.0));
    let mut out = ex.new_output();
    let (mut d, mut s) = empty();
    d[..64].fill(1000);
    s[..64].fill(TOF_STATUS_VALID);
    let n = ex
        .process(
            TofFrameRef {
                distance_mm: &d,
                status: &s,
            },
            &frames(),
            &Body::default(),
            &mut out,
        )
        .unwrap();
    assert_eq!(ex.points().len(), 64);
    for p in ex.points() {
        assert!((p.z - 2.1).abs() < 1e-12, "{p}");
    }
    // Zone (0, 7) of s0: sensor (−t, t, 1) → base (−t, −t, 2.1).
    let t = 19.6875f64.to_radians().tan();
    assert!((ex.points()[7] - Point3::new(-t, -t, 2.1)).norm() < 1e-12);
    // Zone pitch at 1 m (≈ 0.1 m) vs eps 0.1: the wall is one cluster or
    // splits where the pitch exceeds eps; either way every point is used.
    assert!(n >= 1);
    assert_eq!(
        out.iter().map(|o| o.points).sum::<u32>() as usize
            + ex.labels().iter().filter(|&&l| l < 0).count(),
        64
    );
}

#[test]
fn obstacle_centroid_nearest_sensor_and_distance() {
    let c = calib();
    let mut ex = ObstacleExtractor::new(&c, params(0.6, 3, 0.0));
    let mut out = ex.new_output();
    let (mut d, mut s) = empty();
    // s0 zones (3,3) (3,4) (4,3) (4,4) at 0.5 m: centroid sensor (0, 0, 0.5).
    for z in [3 * 8 + 3, 3 * 8 + 4, 4 * 8 + 3, 4 * 8 + 4] {
        d[z] = 500;
        s[z] = TOF_STATUS_VALID;
    }
    s[4 * 8 + 4] = TOF_STATUS_VALID_LARGE_PULSE;
    // An invalid zone with a plausible distance is ignored.
    d[0] = 500;
    s[0] = 0;
    // One isolated point of s1 (zone (0,0) of its 4×4 grid) is noise.
    d[64] = 400;
    s[64] = TOF_STATUS_VALID;
    let n = ex
        .process(
            TofFrameRef {
                distance_mm: &d,
                status: &s,
            },
            &frames(),
            &Body::default(),
            &mut out,
        )
        .unwrap();
    assert_eq!(n, 1);
    assert_eq!(ex.points().len(), 5);
    assert_eq!(ex.labels(), &[0, 0, 0, 0, -1]);
    let o = out[0];
    assert_eq!(o.points, 4);
    assert!(
        close(o.centroid, [0.0, 0.0, 1.6], 1e-12),
        "{:?}",
        o.centroid
    );
    // s0 at (0,0,1.1) is 0.5 m away, s1 at (0,0.3,1.6) only 0.3 m: s1 is x_p.
    assert_eq!((o.sensor, o.sensor_link), (1, 3));
    assert!(
        close(o.sensor_position, [0.0, 0.3, 1.6], 1e-12),
        "{:?}",
        o.sensor_position
    );
    assert!(
        close(o.distance, [0.0, -0.3, 0.0], 1e-12),
        "{:?}",
        o.distance
    );
}

#[test]
fn max_distance_and_range_filters() {
    let c = calib();
    let mut ex = ObstacleExtractor::new(&c, params(0.3, 1, 0.0));
    let mut out = ex.new_output();
    let (mut d, mut s) = empty();
    // Centre zone at d = 0.28: |p| = 0.2807 < d̄, kept.
    d[3 * 8 + 3] = 280;
    // Corner zone at d = 0.28 < d̄ but |p| = 0.28·1.1206 = 0.314 > d̄: dropped.
    d[0] = 280;
    // Centre zone at d = 0.31 > d̄: dropped.
    d[3 * 8 + 4] = 310;
    for z in [0, 3 * 8 + 3, 3 * 8 + 4] {
        s[z] = TOF_STATUS_VALID;
    }
    ex.process(
        TofFrameRef {
            distance_mm: &d,
            status: &s,
        },
        &frames(),
        &Body::default(),
        &mut out,
    )
    .unwrap();
    assert_eq!(ex.points().len(), 1);
    assert!((ex.points()[0].z - 1.38).abs() < 1e-12);
    // Beyond the sensor's 4 m range: dropped even with a large d̄.
    let mut ex = ObstacleExtractor::new(&c, params(100.0, 1, 0.0));
    let (mut d, mut s) = empty();
    d[10] = 4500;
    s[10] = TOF_STATUS_VALID;
    d[11] = 3900;
    s[11] = TOF_STATUS_VALID;
    assert_eq!(
        ex.process(
            TofFrameRef {
                distance_mm: &d,
                status: &s
            },
            &frames(),
            &Body::default(),
            &mut out
        ),
        Ok(1)
    );
    assert_eq!(ex.points().len(), 1);
}

#[test]
fn self_filter_removes_points_inside_capsules() {
    let c = calib();
    let (mut d, mut s) = empty();
    for z in [3 * 8 + 3, 3 * 8 + 4, 4 * 8 + 3, 4 * 8 + 4] {
        d[z] = 500;
        s[z] = TOF_STATUS_VALID;
    }
    // Capsule along link3 z through the points (link z 0.6), lateral
    // offset of the points is 0.5·tan(2.8125°)·√2 = 0.0347 m.
    let caps = [Capsule {
        link: 3,
        a: Vector3::new(0.0, 0.0, 0.55),
        b: Vector3::new(0.0, 0.0, 0.65),
        radius: 0.02,
    }];
    let mut out = Vec::with_capacity(80);
    let mut ex = ObstacleExtractor::new(&c, params(0.6, 3, 0.0));
    assert_eq!(
        ex.process(
            TofFrameRef {
                distance_mm: &d,
                status: &s
            },
            &frames(),
            &Body::from_capsules(caps.to_vec()),
            &mut out
        ),
        Ok(1)
    );
    assert_eq!(ex.points().len(), 4);
    let mut ex = ObstacleExtractor::new(&c, params(0.6, 3, 0.02));
    assert_eq!(
        ex.process(
            TofFrameRef {
                distance_mm: &d,
                status: &s
            },
            &frames(),
            &Body::from_capsules(caps.to_vec()),
            &mut out
        ),
        Ok(0)
    );
    assert!(ex.points().is_empty());
    // A capsule on a link without a frame is an error.
    let bad = [Capsule {
        link: 9,
        ..caps[0].clone()
    }];
    assert_eq!(
        ex.process(
            TofFrameRef {
                distance_mm: &d,
                status: &s
            },
            &frames(),
            &Body::from_capsules(bad.to_vec()),
            &mut out
        ),
        Err(PerceptionError::MissingLinkFrame {
            what: "collision geometry",
            link: 9,
            frames: 4
        })
    );
}

#[test]
fn self_filter_with_convex_pieces_drops_the_points_on_the_body_and_keeps_the_far_ones() {
    let c = calib();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let all_params = params(10.0, 1, 0.0);
    for round in 0..20 {
        // Random distances, so the points spread over a few metres.
        let (mut d, mut s) = empty();
        for z in 0..80 {
            d[z] = rng.random_range(200..2500);
            s[z] = TOF_STATUS_VALID;
        }
        let frame = TofFrameRef {
            distance_mm: &d,
            status: &s,
        };
        // Two boxes among the points, on link 3 and on link 0.
        let body = Body {
            capsules: Vec::new(),
            hulls: vec![
                ConvexHull::from_box(
                    3,
                    Vector3::new(
                        rng.random_range(0.1..0.4),
                        rng.random_range(0.1..0.4),
                        rng.random_range(0.1..0.6),
                    ),
                    &Isometry3::translation(0.0, 0.0, rng.random_range(0.3..1.2)),
                )
                .unwrap(),
                ConvexHull::from_box(
                    0,
                    Vector3::new(0.3, 0.2, 0.4),
                    &Isometry3::new(Vector3::new(0.0, 0.4, 1.8), Vector3::new(0.3, 0.0, 0.2)),
                )
                .unwrap(),
            ],
        };
        let margin = rng.random_range(0.0..0.1);
        let mut out = Vec::with_capacity(80);
        let mut every = ObstacleExtractor::new(&c, all_params);
        every
            .process(frame, &frames(), &Body::default(), &mut out)
            .unwrap();
        let mut filtered = ObstacleExtractor::new(&c, params(10.0, 1, margin));
        filtered.process(frame, &frames(), &body, &mut out).unwrap();
        let f = frames();
        let truth: Vec<(Point3<f64>, f64)> = every
            .points()
            .iter()
            .map(|p| {
                let d = body
                    .hulls
                    .iter()
                    .map(|h| h.shape().distance_to_point(&f[h.link], p, true))
                    .fold(f64::INFINITY, f64::min);
                (*p, d)
            })
            .collect();
        assert!(
            truth.iter().any(|(_, d)| *d <= margin) && truth.iter().any(|(_, d)| *d > margin),
            "round {round}: the body must take some points and leave some"
        );
        // Within the margin: dropped; beyond a box's grown corners (√3·margin): kept.
        let kept = filtered.points();
        for (p, d) in &truth {
            if *d <= margin - 1e-12 {
                assert!(!kept.contains(p), "round {round}: {p} at {d} kept");
            }
            if *d > 3f64.sqrt() * margin + 1e-12 {
                assert!(kept.contains(p), "round {round}: {p} at {d} dropped");
            }
        }
    }
}

#[test]
fn segment_distance_agrees_with_parry() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut inside = 0;
    for _ in 0..2000 {
        let mut r3 = || {
            Point3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            )
        };
        let (a, b, p) = (r3(), r3(), r3());
        let radius = rng.random_range(0.05..0.6);
        let cap = parry3d_f64::shape::Capsule::new(a, b, radius);
        let ours = segment_distance_squared(&p, &a, &b) <= radius * radius;
        let theirs = cap.contains_local_point(&p);
        let margin = (segment_distance_squared(&p, &a, &b).sqrt() - radius).abs();
        if margin > 1e-9 {
            assert_eq!(ours, theirs, "{a} {b} {p} {radius}");
        }
        inside += ours as usize;
    }
    assert!(inside > 100 && inside < 1900, "{inside}");
    // Degenerate segment = sphere.
    let a = Point3::new(1.0, 0.0, 0.0);
    assert_eq!(segment_distance_squared(&Point3::origin(), &a, &a), 1.0);
}

#[test]
fn input_errors_and_capacity() {
    let c = calib();
    let mut ex = ObstacleExtractor::new(&c, params(10.0, 1, 0.0));
    assert_eq!(ex.max_obstacles(), 80);
    let (d, s) = empty();
    let mut out = ex.new_output();
    assert_eq!(
        ex.process(
            TofFrameRef {
                distance_mm: &d[..79],
                status: &s
            },
            &frames(),
            &Body::default(),
            &mut out
        ),
        Err(PerceptionError::FrameLength {
            what: "ToF distance_mm",
            expected: 80,
            got: 79
        })
    );
    assert_eq!(
        ex.process(
            TofFrameRef {
                distance_mm: &d,
                status: &s[..1]
            },
            &frames(),
            &Body::default(),
            &mut out
        ),
        Err(PerceptionError::FrameLength {
            what: "ToF status",
            expected: 80,
            got: 1
        })
    );
    assert!(matches!(
        ex.process(
            TofFrameRef {
                distance_mm: &d,
                status: &s
            },
            &frames()[..3],
            &Body::default(),
            &mut out
        ),
        Err(PerceptionError::MissingLinkFrame {
            what: "ToF sensor",
            link: 3,
            frames: 3
        })
    ));
    let mut small = Vec::with_capacity(79);
    assert!(matches!(
        ex.process(
            TofFrameRef {
                distance_mm: &d,
                status: &s
            },
            &frames(),
            &Body::default(),
            &mut small
        ),
        Err(PerceptionError::OutputCapacity { needed: 80, .. })
    ));
    let mut bad = ObstacleExtractor::new(
        &c,
        TofParams {
            eps: 0.0,
            ..params(10.0, 1, 0.0)
        },
    );
    assert!(matches!(
        bad.process(
            TofFrameRef {
                distance_mm: &d,
                status: &s
            },
            &frames(),
            &Body::default(),
            &mut out
        ),
        Err(PerceptionError::InvalidParam { name: "eps", .. })
    ));

    // Worst case: every zone valid, tiny eps, min_points 1 → one cluster
    // per point, exactly the bound; the Vec is never reallocated.
    let mut ex = ObstacleExtractor::new(
        &c,
        TofParams {
            eps: 1e-6,
            ..params(10.0, 1, 0.0)
        },
    );
    let (cap, ptr) = (out.capacity(), out.as_ptr());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for round in 0..50 {
        let d: Vec<u16> = (0..80).map(|_| rng.random_range(100..3900)).collect();
        let s: Vec<u8> = (0..80)
            .map(|_| {
                if round == 0 || rng.random_bool(0.8) {
                    TOF_STATUS_VALID
                } else {
                    3
                }
            })
            .collect();
        let n = ex
            .process(
                TofFrameRef {
                    distance_mm: &d,
                    status: &s,
                },
                &frames(),
                &Body::default(),
                &mut out,
            )
            .unwrap();
        let valid = s.iter().filter(|&&v| v == TOF_STATUS_VALID).count();
        assert_eq!(n, valid);
        if round == 0 {
            assert_eq!(n, 80);
        }
        assert_eq!((out.capacity(), out.as_ptr()), (cap, ptr));
        // Every obstacle's d is x_o − x_p and x_p is the closest sensor.
        for o in &out {
            let xo = Vector3::from(o.centroid);
            let xp = Vector3::from(o.sensor_position);
            assert!((xo - xp - Vector3::from(o.distance)).norm() < 1e-12);
            for other in [Vector3::new(0.0, 0.0, 1.1), Vector3::new(0.0, 0.3, 1.6)] {
                assert!((xo - xp).norm() <= (xo - other).norm() + 1e-12);
            }
        }
    }
}

/// The worked example of docs/PAYLOADS.md ("ToF zone geometry"), read from
/// the document itself, is what the code computes.
#[test]
fn the_documented_worked_example_is_what_the_code_computes() {
    let doc = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/PAYLOADS.md"),
    )
    .unwrap();
    let start = doc
        .find("**Worked example: the shipped ring**")
        .expect("the worked example");
    let mut rows = 0;
    let table = doc[start..]
        .lines()
        .skip_while(|l| !l.starts_with("| zone"))
        .skip(2)
        .take_while(|l| l.starts_with('|'));
    for line in table {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let k: usize = cells[1].split_whitespace().next().unwrap().parse().unwrap();
        let ij: Vec<usize> = cells[2]
            .split(',')
            .map(|v| v.trim().parse().unwrap())
            .collect();
        assert_eq!(
            (ij[0], ij[1]),
            (k / 8, k % 8),
            "zone {k}: row k / 8, column k % 8"
        );
        let u: Vec<f64> = cells[4]
            .trim_matches(|c| c == '(' || c == ')')
            .split(',')
            .map(|v| v.trim().replace('−', "-").parse().unwrap())
            .collect();
        let d = zone_direction(8, 45.0, k / 8, k % 8);
        for (a, b) in [d.x, d.y, d.z].iter().zip(&u) {
            assert!((a - b).abs() <= 5e-7, "zone {k}: code {d:?}, docs {u:?}");
        }
        rows += 1;
    }
    assert!(rows >= 4, "{rows} rows of the worked example read");
    // The point of zone 9 at 200 mm, also in the text.
    let p = zone_point(8, 45.0, 1, 1, 0.2);
    assert!(
        doc.contains(&format!("({:.6}, {:.6}, 0.200)", p.x, p.y).replace('-', "−")),
        "{p:?}"
    );
}

#[test]
fn every_zone_gets_the_fate_of_the_filter_that_stopped_it() {
    let c = calib();
    // d̄ 0.6, clusters of 3, margin 0.
    let mut ex = ObstacleExtractor::new(&c, params(0.6, 3, 0.0));
    let mut out = ex.new_output();
    let (mut d, mut s) = empty();
    // A 2×2 patch at 0.5 m (a cluster), on the capsule below.
    let patch = [3 * 8 + 3, 3 * 8 + 4, 4 * 8 + 3, 4 * 8 + 4];
    // Four zones at 0.3 m in one row: a second cluster.
    let cluster = [8, 9, 10, 11];
    // One zone alone at 0.2 m in the far corner: noise.
    let noise = 63;
    // Valid but beyond d̄.
    let beyond = 40;
    // A reading with a status that is not valid.
    let invalid = 50;
    for z in patch {
        d[z] = 500;
        s[z] = TOF_STATUS_VALID;
    }
    for z in cluster {
        d[z] = 300;
        s[z] = TOF_STATUS_VALID_LARGE_PULSE;
    }
    d[noise] = 200;
    s[noise] = TOF_STATUS_VALID;
    d[beyond] = 900;
    s[beyond] = TOF_STATUS_VALID;
    d[invalid] = 250;
    let caps = [Capsule {
        link: 3,
        a: Vector3::new(0.0, 0.0, 0.55),
        b: Vector3::new(0.0, 0.0, 0.65),
        radius: 0.05,
    }];
    let frame = TofFrameRef {
        distance_mm: &d,
        status: &s,
    };
    let body = Body::from_capsules(caps.to_vec());
    assert_eq!(ex.process(frame, &frames(), &body, &mut out), Ok(1));
    let fates = ex.zone_fates();
    assert_eq!(fates.len(), 80);
    for z in patch {
        assert_eq!(fates[z], ZoneFate::OnRobot, "zone {z}");
    }
    for z in cluster {
        assert_eq!(fates[z], ZoneFate::Obstacle, "zone {z}");
    }
    assert_eq!(fates[noise], ZoneFate::Noise);
    assert_eq!(fates[beyond], ZoneFate::Beyond);
    assert_eq!(fates[invalid], ZoneFate::Invalid);
    // Every other zone reads "no target": invalid.
    let named = [&patch[..], &cluster[..], &[noise, beyond, invalid][..]].concat();
    for z in (0..80).filter(|z| !named.contains(z)) {
        assert_eq!(fates[z], ZoneFate::Invalid, "zone {z}");
    }
    // The kept points are exactly the zones of fate Obstacle or Noise, at
    // the zone points.
    let kept: Vec<_> = (0..80)
        .filter(|&z| matches!(fates[z], ZoneFate::Obstacle | ZoneFate::Noise))
        .map(|z| ex.zone_points()[z])
        .collect();
    assert_eq!(ex.points(), &kept[..]);
    // A zone point is where the sensor's pose puts the reported distance,
    // whatever its fate: sensor 0 maps (a, b, d) to base (−b, a, 1.1 + d).
    let p = ex.zone_points()[invalid];
    let (i, j) = (invalid / 8, invalid % 8);
    let local = zone_point(8, 45.0, i, j, 0.25);
    assert!(
        close(p.into(), [-local.y, local.x, 1.1 + local.z], 1e-12),
        "{p}"
    );
    // The mounts are the calibration's.
    let mounts: Vec<_> = ex.sensor_mounts().collect();
    assert_eq!(mounts.len(), c.sensors().len());
    assert_eq!(mounts[0].0, c.sensors()[0].link);
}
