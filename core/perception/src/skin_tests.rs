use super::*;
use crate::CalibrationFile;
use crate::test_support::{self, links};
use nalgebra::{Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

fn fixture() -> SkinCalibration {
    test_support::skin()
}

/// link5: rotated +90° about z and moved to (1, 2, 3); hand: moved to (0.5, 0, 0.5).
fn frames() -> Vec<Isometry3<f64>> {
    let mut f = vec![Isometry3::identity(); 9];
    f[5] = Isometry3::from_parts(
        Translation3::new(1.0, 2.0, 3.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
    );
    f[8] = Isometry3::translation(0.5, 0.0, 0.5);
    f
}

fn raw(deltas: &[(usize, i32)]) -> Vec<u16> {
    let mut r = vec![10000u16; 13];
    for &(k, d) in deltas {
        r[k] = (10000 + d).clamp(0, 65535) as u16;
    }
    r
}

fn close(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
}

fn params(min_taxels: usize) -> SkinParams {
    SkinParams {
        threshold: 500.0,
        min_taxels,
    }
}

#[test]
fn one_blob() {
    let c = fixture();
    let mut ex = ContactExtractor::new(&c, params(1));
    let mut out = ex.new_output();
    // 4, 1, 5 active; 8 below threshold; 0 below baseline.
    let r = raw(&[(4, 3000), (1, 1000), (5, 1000), (8, 400), (0, -5000)]);
    let n = ex
        .process(TactileFrameRef { raw: &r }, &frames(), &mut out)
        .unwrap();
    assert_eq!(n, 1);
    let k = out[0];
    assert_eq!((k.link, k.taxels, k.force), (5, 3, 5000.0));
    // Link frame centroid (0.0015, 0.065, -0.2015) → base (1 - y, 2 + x, 3 + z).
    assert!(close(k.point, [0.935, 2.0015, 2.7985]), "{:?}", k.point);
    // Outward +y of link5 is base −x; the force points into the body: +x.
    assert!(close(k.normal, [1.0, 0.0, 0.0]), "{:?}", k.normal);
}

#[test]
fn two_separated_blobs_and_min_taxels() {
    let c = fixture();
    let r = raw(&[(0, 2000), (7, 1000), (8, 1500)]);
    let mut ex = ContactExtractor::new(&c, params(1));
    let mut out = ex.new_output();
    assert_eq!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Ok(2)
    );
    assert_eq!((out[0].taxels, out[0].force), (1, 2000.0));
    // Taxel 0 at link (-0.0075, 0.065, -0.2075).
    assert!(
        close(out[0].point, [0.935, 1.9925, 2.7925]),
        "{:?}",
        out[0].point
    );
    assert_eq!((out[1].taxels, out[1].force), (2, 2500.0));
    // x = (0·1000 + 0.0075·1500)/2500 = 0.0045, z = -0.1925.
    assert!(
        close(out[1].point, [0.935, 2.0045, 2.8075]),
        "{:?}",
        out[1].point
    );

    let mut ex = ContactExtractor::new(&c, params(2));
    assert_eq!(ex.max_contacts(), 6);
    let mut out = ex.new_output();
    assert_eq!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Ok(1)
    );
    assert_eq!(out[0].force, 2500.0);
}

#[test]
fn noise_below_threshold_gives_no_contact() {
    let c = fixture();
    let mut ex = ContactExtractor::new(&c, params(1));
    let mut out = ex.new_output();
    out.push(PsContact::default()); // stale content must be cleared
    let r = vec![10400u16; 13];
    assert_eq!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Ok(0)
    );
    assert!(out.is_empty());
    // Exactly at threshold is not active either.
    let r = vec![10500u16; 13];
    assert_eq!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Ok(0)
    );
}

#[test]
fn blob_across_links_does_not_merge() {
    let c = fixture();
    let mut ex = ContactExtractor::new(&c, params(1));
    let mut out = ex.new_output();
    // 2 (link5) and 9 (hand) are calibration neighbours; 10 is 9's neighbour.
    let r = raw(&[(2, 1000), (9, 1000), (10, 1000)]);
    assert_eq!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Ok(2)
    );
    assert_eq!((out[0].link, out[0].taxels), (5, 1));
    assert_eq!((out[1].link, out[1].taxels, out[1].force), (8, 2, 2000.0));
    assert!(
        close(out[1].point, [0.50375, 0.0, 0.55]),
        "{:?}",
        out[1].point
    );
    assert!(
        close(out[1].normal, [0.0, 0.0, -1.0]),
        "{:?}",
        out[1].normal
    );
}

#[test]
fn saturated_readings_are_clamped() {
    let c = fixture();
    let mut ex = ContactExtractor::new(&c, params(1));
    let mut out = ex.new_output();
    let mut r = vec![10000u16; 13];
    r[11] = 60000;
    assert_eq!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Ok(1)
    );
    assert_eq!(out[0].force, 25000.0);
}

#[test]
fn input_errors() {
    let c = fixture();
    let mut ex = ContactExtractor::new(&c, params(1));
    let mut out = ex.new_output();
    let r = vec![10000u16; 12];
    assert_eq!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Err(PerceptionError::FrameLength {
            what: "tactile frame",
            expected: 13,
            got: 12
        })
    );
    let r = vec![10000u16; 13];
    assert!(matches!(
        ex.process(TactileFrameRef { raw: &r }, &frames()[..8], &mut out),
        Err(PerceptionError::MissingLinkFrame {
            link: 8,
            frames: 8,
            ..
        })
    ));
    let mut small = Vec::with_capacity(2);
    assert!(matches!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut small),
        Err(PerceptionError::OutputCapacity { needed: 13, .. })
    ));
    let mut ex = ContactExtractor::new(
        &c,
        SkinParams {
            threshold: f64::NAN,
            ..SkinParams::default()
        },
    );
    assert!(matches!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Err(PerceptionError::InvalidParam {
            name: "threshold",
            ..
        })
    ));
}

/// A w×h grid on one link with 4-neighbourhood, normals +z.
fn grid(w: usize, h: usize) -> SkinCalibration {
    let mut s = String::from(
        "[skin]\nname = \"grid\"\nbaseline = 10000\nmin_raw = 1000\nmax_raw = 35000\n[[patch]]\nname = \"g\"\nlink = \"panda_link5\"\ntaxels = [\n",
    );
    for r in 0..h {
        for c in 0..w {
            let id = r * w + c;
            let mut nb = Vec::new();
            if c > 0 {
                nb.push(id - 1);
            }
            if c + 1 < w {
                nb.push(id + 1);
            }
            if r > 0 {
                nb.push(id - w);
            }
            if r + 1 < h {
                nb.push(id + w);
            }
            s += &format!(
                "{{ id = {id}, position = [{}, {}, 0.0], normal = [0.0, 0.0, 1.0], neighbours = {nb:?} }},\n",
                c as f64 * 0.0075,
                r as f64 * 0.0075
            );
        }
    }
    s += "]\n";
    SkinCalibration::from_str(&s, Path::new("grid.toml"), &links).unwrap()
}

/// Union-find reference: number of 4-connected components of `active`.
fn components(w: usize, h: usize, active: &[bool]) -> usize {
    let mut parent: Vec<usize> = (0..w * h).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for r in 0..h {
        for c in 0..w {
            let id = r * w + c;
            for other in [(c + 1 < w).then(|| id + 1), (r + 1 < h).then(|| id + w)]
                .into_iter()
                .flatten()
            {
                if active[id] && active[other] {
                    let (a, b) = (find(&mut parent, id), find(&mut parent, other));
                    parent[a] = b;
                }
            }
        }
    }
    (0..w * h)
        .filter(|&k| active[k] && find(&mut parent, k) == k)
        .count()
}

#[test]
fn output_capacity_is_never_exceeded() {
    let (w, h) = (10, 10);
    let c = grid(w, h);
    let mut ex = ContactExtractor::new(&c, params(1));
    let mut out = ex.new_output();
    let cap = out.capacity();
    let ptr = out.as_ptr();
    // Checkerboard: 50 isolated taxels, the worst case for 4-neighbourhood.
    let r: Vec<u16> = (0..w * h)
        .map(|k| {
            if (k / w + k % w) % 2 == 0 {
                12000
            } else {
                10000
            }
        })
        .collect();
    assert_eq!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Ok(50)
    );
    // All active: one contact of 100 taxels.
    let r = vec![12000u16; w * h];
    assert_eq!(
        ex.process(TactileFrameRef { raw: &r }, &frames(), &mut out),
        Ok(1)
    );
    assert_eq!(out[0].taxels, 100);
    // Random patterns against a union-find reference.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..200 {
        let p = rng.random_range(0.0..1.0);
        let active: Vec<bool> = (0..w * h).map(|_| rng.random_bool(p)).collect();
        let r: Vec<u16> = active
            .iter()
            .map(|&a| {
                if a {
                    rng.random_range(10501..35000)
                } else {
                    rng.random_range(9000..10500)
                }
            })
            .collect();
        let n = ex
            .process(TactileFrameRef { raw: &r }, &frames(), &mut out)
            .unwrap();
        assert_eq!(n, components(w, h, &active));
        let total: f64 = r
            .iter()
            .filter(|&&v| v > 10500)
            .map(|&v| f64::from(v) - 10000.0)
            .sum();
        let got: f64 = out.iter().map(|c| c.force).sum();
        assert!((total - got).abs() < 1e-6);
        assert_eq!(
            out.iter().map(|c| c.taxels as usize).sum::<usize>(),
            active.iter().filter(|&&a| a).count()
        );
        assert_eq!((out.capacity(), out.as_ptr()), (cap, ptr));
    }
}
