//! Composer tests: strict priority, projector properties, boundedness, activation continuity,
//! the paper's three tasks against nalgebra, and input validation.

use super::*;
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cell::Cell;

fn runner(cases: u32, seed: u8) -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            max_global_rejects: 100_000,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]),
    )
}

fn random(rng: &mut ChaCha8Rng, len: usize) -> Vec<f64> {
    (0..len).map(|_| rng.random_range(-1.0..1.0)).collect()
}

fn mat(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, v)
}

/// Singular values and right singular vectors `(σ_i, v_i)` of `m`, from nalgebra's SVD.
///
/// nalgebra 0.34's SVD sometimes returns factors that do not reconstruct the matrix
/// (errors up to 1e-2 on rank-deficient or badly scaled 4×7 to 30×30 inputs, with default or
/// tightened tolerances), so its reconstruction is checked and, when it fails, the reference
/// falls back to nalgebra's symmetric eigen-decomposition of `mᵀm` (σ_i = √λ_i).
fn right_singular(m: &DMatrix<f64>) -> Vec<(f64, DVector<f64>)> {
    let scale = 1.0 + m.amax();
    if let Some(s) = m.clone().try_svd(true, true, 1e-14, 0) {
        let ok = s
            .clone()
            .recompose()
            .map(|r| (r - m).amax() < 1e-13 * scale)
            .unwrap_or(false);
        if ok {
            let vt = s.v_t.expect("v requested");
            return s
                .singular_values
                .iter()
                .enumerate()
                .map(|(i, &x)| (x, vt.row(i).transpose()))
                .collect();
        }
    }
    let e = (m.transpose() * m).symmetric_eigen();
    let rec = &e.eigenvectors * DMatrix::from_diagonal(&e.eigenvalues) * e.eigenvectors.transpose();
    assert!(
        (rec - m.transpose() * m).amax() < 1e-12 * scale * scale,
        "eigen reconstruction"
    );
    e.eigenvalues
        .iter()
        .enumerate()
        .map(|(i, &l)| (l.max(0.0).sqrt(), e.eigenvectors.column(i).into_owned()))
        .collect()
}

/// `Σ v_i g(σ_i) v_iᵀ mᵀ`: the generalised inverse with `σ⁺ = σ·g(σ)`.
fn spectral_inverse(m: &DMatrix<f64>, g: impl Fn(f64) -> f64) -> DMatrix<f64> {
    let mut out = DMatrix::zeros(m.ncols(), m.ncols());
    for (s, v) in right_singular(m) {
        out += &v * g(s) * v.transpose();
    }
    out * m.transpose()
}

/// Singular values of `m` (as computed by [`right_singular`]).
fn singular_values(m: &DMatrix<f64>) -> Vec<f64> {
    right_singular(m).into_iter().map(|(s, _)| s).collect()
}

/// Moore–Penrose pseudo-inverse; singular values below 1e-6 (the accuracy floor of the
/// eigen fallback) count as zero.
fn pinv(m: &DMatrix<f64>) -> DMatrix<f64> {
    spectral_inverse(m, |s| if s > 1e-6 { 1.0 / (s * s) } else { 0.0 })
}

fn amax_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn jq(j: &[f64], rows: usize, q: &[f64]) -> Vec<f64> {
    let n = q.len();
    (0..rows)
        .map(|i| (0..n).map(|k| j[i * n + k] * q[k]).sum())
        .collect()
}

/// sup over σ of the regularised inverse σ/(σ² + p(σ)), on a fine grid, with a margin.
fn sup_inverse(cfg: &ComposerConfig) -> f64 {
    let svo = cfg.svo();
    let top = 2.0 * cfg.sigma_threshold;
    let sup = (0..=200_000)
        .map(|k| svo.inverse(top * k as f64 / 200_000.0))
        .fold(0.0, f64::max);
    sup.max(1.0 / cfg.sigma_threshold) * 1.001
}

struct Task {
    form: Form,
    rows: usize,
    j: Vec<f64>,
    xdot: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
}

impl Task {
    fn level(&self) -> Level<'_> {
        Level {
            form: self.form,
            rows: self.rows,
            jacobian: &self.j,
            reference: &self.xdot,
            gradient: &self.v,
            activation: &self.a,
        }
    }
}

fn random_tasks(rng: &mut ChaCha8Rng, n: usize, rows: &[usize], gradient_ok: bool) -> Vec<Task> {
    rows.iter()
        .map(|&m| {
            let form = if gradient_ok && rng.random_bool(0.3) {
                Form::Gradient
            } else {
                Form::Reference
            };
            Task {
                form,
                rows: m,
                j: random(rng, m * n),
                xdot: random(rng, m),
                v: random(rng, n),
                a: vec![1.0; m],
            }
        })
        .collect()
}

/// Split up to `budget` rows into `k` levels of ≥ 1 row.
fn split_rows(rng: &mut ChaCha8Rng, k: usize, budget: usize) -> Vec<usize> {
    let mut rows = vec![1; k];
    let mut left = budget.saturating_sub(k);
    for r in rows.iter_mut() {
        let extra = rng.random_range(0..=left.min(4));
        *r += extra;
        left -= extra;
    }
    rows
}

/// Independent implementation of the documented formula with nalgebra's SVD.
fn reference_compose(
    n: usize,
    tasks: &[Task],
    cfg: &ComposerConfig,
) -> (DVector<f64>, DMatrix<f64>) {
    let svo = cfg.svo();
    let mut q = DVector::zeros(n);
    let mut p = DMatrix::identity(n, n);
    for t in tasks {
        let m = t.rows;
        let j = mat(m, n, &t.j);
        let x = &j * &p;
        let sa = DMatrix::from_diagonal(&DVector::from_iterator(m, t.a.iter().map(|a| a.sqrt())));
        let a32 =
            DMatrix::from_diagonal(&DVector::from_iterator(m, t.a.iter().map(|a| a.powf(1.5))));
        let xt = &sa * &x;
        let xsharp = if m > 0 {
            spectral_inverse(&xt, |s| svo.weight(s))
        } else {
            DMatrix::zeros(n, 0)
        };
        let xplus = &xsharp * &a32;
        match t.form {
            Form::Gradient => q += &p * DVector::from_column_slice(&t.v),
            Form::Reference => {
                let r = DVector::from_column_slice(&t.xdot) - &j * &q;
                q += &p * &xplus * r;
            }
        }
        p = match cfg.projector {
            ProjectorMode::Recursive => &p - &p * &xplus * &x,
            ProjectorMode::Paper => DMatrix::identity(n, n) - &xplus * &x,
        };
    }
    (q, p)
}

#[test]
fn default_config_is_valid_and_validation_names_the_field() {
    ComposerConfig::default().validate().expect("valid");
    let bad = ComposerConfig {
        damping: -1.0,
        ..ComposerConfig::default()
    };
    assert_eq!(bad.validate(), Err(ComposerConfigError::Damping(-1.0)));
    let bad = ComposerConfig {
        sigma_threshold: 0.0,
        ..ComposerConfig::default()
    };
    assert_eq!(
        bad.validate(),
        Err(ComposerConfigError::SigmaThreshold(0.0))
    );
    let bad = ComposerConfig {
        damping: f64::NAN,
        ..ComposerConfig::default()
    };
    assert!(bad.validate().is_err());
}

/// (a) + (b): strict priority and projector properties on well-conditioned, fully active
/// stacks, for both forms.
#[test]
fn strict_priority_and_projector_properties() {
    let cfg = ComposerConfig::default();
    let ran = Cell::new(0usize);
    let strat = (2usize..=30, 1usize..=5, any::<u64>());
    runner(192, 1)
        .run(&strat, |(n, k, seed)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let k = k.min(n);
            let rows = split_rows(&mut rng, k, n);
            let tasks = random_tasks(&mut rng, n, &rows, true);
            let max_rows = *rows.iter().max().expect("k ≥ 1");
            let mut c = Composer::new(n, max_rows, cfg);
            c.begin();
            let mut achieved: Vec<Vec<f64>> = Vec::new();
            for (idx, t) in tasks.iter().enumerate() {
                let st = c.add(&t.level()).expect("valid level");
                // only well-conditioned stacks are exact
                prop_assume!(st.min_singular >= 2.0 * cfg.sigma_threshold);
                prop_assert_eq!(st.rank, t.rows);
                achieved.push(jq(&t.j, t.rows, c.qdot()));
                let p = mat(n, n, c.projector());
                let tol = 1e-11 * (n * n) as f64;
                prop_assert!((&p - p.transpose()).amax() < tol, "P symmetric");
                prop_assert!((&p * &p - &p).amax() < tol, "P idempotent");
                for h in &tasks[..=idx] {
                    let jp = mat(h.rows, n, &h.j) * &p;
                    prop_assert!(jp.amax() < tol, "J_i P_k = 0 for i ≤ k");
                }
                if t.form == Form::Reference {
                    prop_assert!(
                        st.residual < 1e-9 * n as f64,
                        "task met exactly: {}",
                        st.residual
                    );
                    prop_assert!(amax_diff(&achieved[idx], &t.xdot) < 1e-9 * n as f64);
                } else {
                    prop_assert_eq!(st.residual, 0.0);
                }
            }
            // every higher task's J_i q̇ is unchanged by all the lower ones
            for (t, before) in tasks.iter().zip(&achieved) {
                let after = jq(&t.j, t.rows, c.qdot());
                let scale = 1.0 + norm(before);
                prop_assert!(amax_diff(&after, before) < 1e-9 * n as f64 * scale);
            }
            // and the result is the independent nalgebra computation of the same formula
            let (q_ref, p_ref) = reference_compose(n, &tasks, &cfg);
            prop_assert!(
                amax_diff(c.qdot(), q_ref.as_slice()) < 1e-8 * n as f64 * (1.0 + q_ref.amax())
            );
            prop_assert!(amax_diff(c.projector(), p_ref.transpose().as_slice()) < 1e-9 * n as f64);
            ran.set(ran.get() + 1);
            Ok(())
        })
        .expect("strict priority");
    let ran = ran.get();
    assert!(ran >= 96, "too many rejected cases: only {ran} ran");
}

/// Partial activations, rank deficiency, more rows than DoF, Paper mode: the composer equals
/// the nalgebra implementation of the documented formula.
#[test]
fn matches_nalgebra_reference_of_documented_formula() {
    let strat = (1usize..=12, 1usize..=5, any::<u64>(), any::<bool>());
    runner(128, 2)
        .run(&strat, |(n, k, seed, paper)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let rows: Vec<usize> = (0..k).map(|_| rng.random_range(0..=n + 2)).collect();
            let mut tasks = random_tasks(&mut rng, n, &rows, true);
            for t in tasks.iter_mut() {
                for a in t.a.iter_mut() {
                    *a = match rng.random_range(0..4) {
                        0 => 0.0,
                        1 => 1.0,
                        _ => rng.random_range(0.0..=1.0),
                    };
                }
                if rng.random_bool(0.3) && t.rows >= 2 {
                    // a dependent row
                    let n0 = n;
                    for c in 0..n0 {
                        t.j[n0 + c] = t.j[c] * 0.5;
                    }
                }
            }
            let cfg = ComposerConfig {
                projector: if paper {
                    ProjectorMode::Paper
                } else {
                    ProjectorMode::Recursive
                },
                ..ComposerConfig::default()
            };
            let mut c = Composer::new(n, n + 2, cfg);
            c.begin();
            for t in &tasks {
                c.add(&t.level()).expect("valid");
            }
            let (q_ref, p_ref) = reference_compose(n, &tasks, &cfg);
            let scale = 1.0 + q_ref.amax();
            prop_assert!(
                amax_diff(c.qdot(), q_ref.as_slice()) < 1e-8 * scale,
                "q̇ {:?} vs {:?}",
                c.qdot(),
                q_ref.as_slice()
            );
            let p_ours = mat(n, n, c.projector());
            prop_assert!((&p_ours - &p_ref).amax() < 1e-8 * (1.0 + p_ref.amax()));
            Ok(())
        })
        .expect("matches reference");
}

/// (c) q̇ stays bounded near singular task matrices, where the undamped inverse explodes.
#[test]
fn bounded_near_singularities() {
    let cfg = ComposerConfig::default();
    let sup = sup_inverse(&cfg);
    let strat = (2usize..=30, any::<u64>(), -12.0f64..-3.0);
    let exploded = Cell::new(0usize);
    runner(128, 3)
        .run(&strat, |(n, seed, log_eps)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let eps = 10f64.powf(log_eps);
            // level 1: one well-conditioned row; level 2: two nearly dependent rows
            let j1 = random(&mut rng, n);
            let base = random(&mut rng, n);
            let dir = random(&mut rng, n);
            let mut j2 = base.clone();
            j2.extend(base.iter().zip(&dir).map(|(b, d)| b + eps * d));
            let x1 = random(&mut rng, 1);
            let x2 = random(&mut rng, 2);
            let mut c = Composer::new(n, 2, cfg);
            c.begin();
            c.add(&Level::reference(1, &j1, &x1, &[1.0]))
                .expect("valid");
            let q1 = c.qdot().to_vec();
            let r: Vec<f64> = x2.iter().zip(jq(&j2, 2, &q1)).map(|(x, y)| x - y).collect();
            let st = c
                .add(&Level::reference(2, &j2, &x2, &[1.0, 1.0]))
                .expect("valid");
            prop_assert!(st.min_singular < 1e-2);
            let dq: Vec<f64> = c.qdot().iter().zip(&q1).map(|(a, b)| a - b).collect();
            // P after level 1 is an orthogonal projector, so ‖Δq̇‖ ≤ sup σ⁺ · ‖r‖
            prop_assert!(
                norm(&dq) <= sup * norm(&r) * (1.0 + 1e-9),
                "{} > {}",
                norm(&dq),
                sup * norm(&r)
            );
            // the plain pseudo-inverse of the same step
            let p1 = DMatrix::identity(n, n) - pinv(&mat(1, n, &j1)) * mat(1, n, &j1);
            let x = mat(2, n, &j2) * &p1;
            let plain_dq = spectral_inverse(&x, |s| if s > 0.0 { 1.0 / (s * s) } else { 0.0 })
                * DVector::from_column_slice(&r);
            if plain_dq.norm() > 100.0 * sup * norm(&r) {
                exploded.set(exploded.get() + 1);
            }
            Ok(())
        })
        .expect("bounded");
    let exploded = exploded.get();
    assert!(
        exploded > 10,
        "the scenario should make the plain inverse explode ({exploded})"
    );
}

fn ramp_max_step(
    n: usize,
    tasks: &mut [Task],
    which: (usize, usize),
    steps: usize,
    cfg: &ComposerConfig,
) -> f64 {
    let mut c = Composer::new(n, 8, *cfg);
    let mut prev: Option<Vec<f64>> = None;
    let mut max_step: f64 = 0.0;
    for s in 0..=steps {
        tasks[which.0].a[which.1] = s as f64 / steps as f64;
        c.begin();
        for t in tasks.iter() {
            c.add(&t.level()).expect("valid");
        }
        if let Some(p) = &prev {
            let d: Vec<f64> = p.iter().zip(c.qdot()).map(|(a, b)| a - b).collect();
            max_step = max_step.max(norm(&d));
        }
        prev = Some(c.qdot().to_vec());
    }
    max_step
}

/// (d) q̇ is continuous through an activation ramp: the largest step between consecutive
/// ramp points shrinks ∝ 1/N once N resolves the regularisation band (where the SVO inverse
/// is steepest, slope ≈ ‖r‖/σ_thr), and there is no jump at a = 0⁺ (which plain row scaling
/// of the pseudo-inverse has).
#[test]
fn continuous_through_activation_ramps() {
    let cfg = ComposerConfig::default();
    let n = 7;
    for seed in 0..2u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
        let mut tasks = random_tasks(&mut rng, n, &[2, 3, 2], false);
        tasks[0].form = Form::Gradient;
        for which in [(0, 0), (1, 2), (2, 1)] {
            let mut steps = Vec::new();
            for n_steps in [300, 3000, 30_000] {
                steps.push(ramp_max_step(n, &mut tasks, which, n_steps, &cfg));
            }
            tasks[which.0].a[which.1] = 1.0;
            println!("seed {seed} row {which:?}: largest step for N = 300, 3000, 30000: {steps:?}");
            assert!(
                steps.windows(2).all(|w| w[0] >= w[1]),
                "{which:?} {steps:?}"
            );
            let r = steps[1] / steps[2];
            assert!(
                (7.0..=13.0).contains(&r),
                "seed {seed} row {which:?}: steps {steps:?}"
            );
            assert!(
                steps[0] / steps[1] >= 1.5,
                "seed {seed} row {which:?}: steps {steps:?}"
            );

            // a → 0⁺: no jump
            let mut q_at = |a: f64| {
                tasks[which.0].a[which.1] = a;
                let mut c = Composer::new(n, 8, cfg);
                for t in tasks.iter() {
                    c.add(&t.level()).expect("valid");
                }
                c.qdot().to_vec()
            };
            let q0 = q_at(0.0);
            let q_tiny = q_at(1e-9);
            let q_one = q_at(1.0);
            let q_micro = q_at(1e-12);
            // q̇(a) − q̇(0) = O(a): Lipschitz at 0, no jump
            assert!(amax_diff(&q0, &q_tiny) < 1e-6, "jump at a = 0⁺");
            assert!(amax_diff(&q0, &q_micro) < 1e-9, "jump at a = 0⁺");
            assert!(amax_diff(&q0, &q_one) > 1e-3, "the row matters");
            tasks[which.0].a[which.1] = 1.0;
        }
    }
    // the scenario is one where plain row scaling of the pseudo-inverse jumps
    let j = [1.0, 0.0, 0.0, 0.3, 1.0, 0.0];
    let x = DVector::from_column_slice(&[0.5, 1.0]);
    let naive = |a: f64| {
        let ad = DMatrix::from_diagonal(&DVector::from_column_slice(&[1.0, a]));
        pinv(&(&ad * mat(2, 3, &j))) * (&ad * &x)
    };
    assert!(
        (naive(1e-5) - naive(0.0)).norm() > 0.5,
        "naive row scaling jumps"
    );
    let ours = |a: f64| {
        let mut c = Composer::new(3, 2, cfg);
        c.add(&Level::reference(2, &j, x.as_slice(), &[1.0, a]))
            .expect("valid");
        c.qdot().to_vec()
    };
    // O(a) with slope ≈ ‖r‖·|x₁·x₂|/λ ≈ 15 here
    assert!(amax_diff(&ours(1e-5), &ours(0.0)) < 1e-3);
    assert!(amax_diff(&ours(1e-9), &ours(0.0)) < 1e-7);
}

/// (e) The paper's three tasks: contact (gradient, eq. 6), trajectory (eq. 11), obstacle
/// (eq. 19), against nalgebra's SVD pseudo-inverse; Recursive with P_e = P_H − (J_e P_H)^#(J_e P_H),
/// Paper with eq. 18's P_e = I − (J_e P_H)^#(J_e P_H).
#[test]
fn paper_three_tasks_equal_eq_6_11_19() {
    let strat = (1usize..=3, 1usize..=4, any::<u64>());
    let ran = Cell::new(0usize);
    let paper_disturbs = Cell::new(0usize);
    runner(160, 5)
        .run(&strat, |(m_c, n_d, seed)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let n = 7;
            let (gc, ge, gd) = (5e-6, 2.0, 0.16);
            let hc = random(&mut rng, m_c * n);
            let f: Vec<f64> = (0..m_c).map(|_| rng.random_range(0.0..2000.0)).collect();
            let je = random(&mut rng, 3 * n);
            let e: Vec<f64> = (0..3).map(|_| rng.random_range(-0.05..0.05)).collect();
            let xs: Vec<f64> = (0..3).map(|_| rng.random_range(-0.02..0.02)).collect();
            let hd = random(&mut rng, n_d * n);
            let d: Vec<f64> = (0..n_d).map(|_| rng.random_range(0.05..0.3)).collect();

            let hc_m = mat(m_c, n, &hc);
            let je_m = mat(3, n, &je);
            let hd_m = mat(n_d, n, &hd);
            let id = DMatrix::<f64>::identity(n, n);
            let qc = gc * hc_m.transpose() * DVector::from_column_slice(&f); // eq. 6
            let ph = &id - pinv(&hc_m) * &hc_m; // eq. 9
            let jeph = &je_m * &ph;
            let xe = -ge * DVector::from_column_slice(&e) + DVector::from_column_slice(&xs);
            let qe = &qc + pinv(&jeph) * (&xe - &je_m * &qc); // eq. 11
            let xd = -gd * DVector::from_column_slice(&d);
            let pe_rec = &ph - pinv(&jeph) * &jeph;
            let pe_paper = &id - pinv(&jeph) * &jeph; // eq. 18
            let eq19 = |pe: &DMatrix<f64>| &qe + pinv(&(&hd_m * pe)) * (&xd - &hd_m * &qe);

            let cfg = ComposerConfig::default();
            // exactness needs every non-zero singular value above the SVO threshold
            let conditioned = |m: &DMatrix<f64>| {
                singular_values(m)
                    .iter()
                    .all(|&s| s < 1e-6 || s >= 2.0 * cfg.sigma_threshold)
            };
            prop_assume!(conditioned(&hc_m) && conditioned(&jeph));
            prop_assume!(conditioned(&(&hd_m * &pe_rec)) && conditioned(&(&hd_m * &pe_paper)));

            let v = qc.as_slice().to_vec();
            let xe_v = xe.as_slice().to_vec();
            let xd_v = xd.as_slice().to_vec();
            for (mode, expected) in [
                (ProjectorMode::Recursive, eq19(&pe_rec)),
                (ProjectorMode::Paper, eq19(&pe_paper)),
            ] {
                let mut c = Composer::new(
                    n,
                    4,
                    ComposerConfig {
                        projector: mode,
                        ..cfg
                    },
                );
                c.begin();
                c.add(&Level::gradient(m_c, &hc, &v, &vec![1.0; m_c]))
                    .expect("contact");
                prop_assert!(amax_diff(c.qdot(), qc.as_slice()) < 1e-15);
                prop_assert!(amax_diff(c.projector(), ph.transpose().as_slice()) < 1e-12);
                c.add(&Level::reference(3, &je, &xe_v, &[1.0; 3]))
                    .expect("trajectory");
                prop_assert!(amax_diff(c.qdot(), qe.as_slice()) < 1e-10, "eq. 11");
                c.add(&Level::reference(n_d, &hd, &xd_v, &vec![1.0; n_d]))
                    .expect("obstacle");
                prop_assert!(
                    amax_diff(c.qdot(), expected.as_slice()) < 1e-10,
                    "{mode:?}: {:?} vs eq. 19 {:?}",
                    c.qdot(),
                    expected.as_slice()
                );
                // the documented difference: Paper lets the obstacle task disturb H_c q̇
                let hc_dist = (&hc_m * (DVector::from_column_slice(c.qdot()) - &qe)).amax();
                match mode {
                    ProjectorMode::Recursive => prop_assert!(hc_dist < 1e-10),
                    ProjectorMode::Paper => {
                        if hc_dist > 1e-3 {
                            paper_disturbs.set(paper_disturbs.get() + 1);
                        }
                    }
                }
            }
            ran.set(ran.get() + 1);
            Ok(())
        })
        .expect("paper equations");
    let (ran, paper_disturbs) = (ran.get(), paper_disturbs.get());
    assert!(ran >= 80, "too many rejected cases: {ran}");
    assert!(
        paper_disturbs >= ran / 2,
        "eq. 18 should usually disturb the contact task ({paper_disturbs}/{ran})"
    );
}

#[test]
fn errors_name_the_input_and_leave_state_unchanged() {
    let n = 3;
    let mut c = Composer::new(n, 2, ComposerConfig::default());
    c.add(&Level::reference(1, &[1.0, 0.0, 0.0], &[0.3], &[1.0]))
        .expect("valid");
    let (q0, p0) = (c.qdot().to_vec(), c.projector().to_vec());
    let j2 = [0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let cases: Vec<(Level<'_>, ComposeError)> = vec![
        (
            Level::reference(3, &[0.0; 9], &[0.0; 3], &[1.0; 3]),
            ComposeError::TooManyRows {
                rows: 3,
                max_rows: 2,
            },
        ),
        (
            Level::reference(2, &j2[..5], &[0.0; 2], &[1.0; 2]),
            ComposeError::Length {
                field: "jacobian",
                expected: 6,
                found: 5,
            },
        ),
        (
            Level::reference(2, &j2, &[0.0; 1], &[1.0; 2]),
            ComposeError::Length {
                field: "reference",
                expected: 2,
                found: 1,
            },
        ),
        (
            Level::gradient(2, &j2, &[0.0; 2], &[1.0; 2]),
            ComposeError::Length {
                field: "gradient",
                expected: 3,
                found: 2,
            },
        ),
        (
            Level::reference(2, &j2, &[0.0; 2], &[1.0; 3]),
            ComposeError::Length {
                field: "activation",
                expected: 2,
                found: 3,
            },
        ),
        (
            Level::reference(
                2,
                &[0.0, 1.0, 0.0, 0.0, f64::INFINITY, 1.0],
                &[0.0; 2],
                &[1.0; 2],
            ),
            ComposeError::NonFiniteJacobian {
                row: 1,
                col: 1,
                value: f64::INFINITY,
            },
        ),
        (
            Level::reference(2, &j2, &[0.0, -f64::INFINITY], &[1.0; 2]),
            ComposeError::NonFinite {
                field: "reference",
                index: 1,
                value: -f64::INFINITY,
            },
        ),
        (
            Level::gradient(2, &j2, &[0.0, 0.0, f64::INFINITY], &[1.0; 2]),
            ComposeError::NonFinite {
                field: "gradient",
                index: 2,
                value: f64::INFINITY,
            },
        ),
        (
            Level::reference(2, &j2, &[0.0; 2], &[1.0, 1.5]),
            ComposeError::ActivationOutOfRange {
                index: 1,
                value: 1.5,
            },
        ),
        (
            Level::reference(
                2,
                &[0.0, 0.5, 0.0, 0.0, 0.0, 0.5],
                &[1.7e308, 1.7e308],
                &[1.0; 2],
            ),
            ComposeError::NonFiniteResult,
        ),
    ];
    for (level, expected) in cases {
        assert_eq!(c.add(&level), Err(expected));
        assert!(!expected.to_string().is_empty());
        assert_eq!(c.qdot(), &q0[..]);
        assert_eq!(c.projector(), &p0[..]);
    }
    let nan = c.add(&Level::reference(2, &j2, &[f64::NAN, 0.0], &[1.0; 2]));
    assert!(matches!(
        nan,
        Err(ComposeError::NonFinite {
            field: "reference",
            index: 0,
            ..
        })
    ));
    let nan = c.add(&Level::reference(2, &j2, &[0.0; 2], &[f64::NAN, 0.0]));
    assert!(matches!(
        nan,
        Err(ComposeError::NonFinite {
            field: "activation",
            index: 0,
            ..
        })
    ));
    assert_eq!(
        ComposeError::NonFiniteJacobian {
            row: 1,
            col: 2,
            value: f64::NAN
        }
        .to_string(),
        "jacobian[1, 2] is not finite (NaN)"
    );
}

#[test]
fn hand_computed_stats_and_empty_levels() {
    let cfg = ComposerConfig::default();
    let mut c = Composer::new(2, 3, cfg);
    // empty levels change nothing (gradient adds P v = v)
    let s = c.add(&Level::reference(0, &[], &[], &[])).expect("empty");
    assert_eq!(
        s,
        LevelStats {
            rank: 0,
            min_singular: 0.0,
            residual: 0.0
        }
    );
    assert_eq!(c.projector(), &[1.0, 0.0, 0.0, 1.0]);
    c.add(&Level::gradient(0, &[], &[0.1, 0.2], &[]))
        .expect("empty gradient");
    assert_eq!(c.qdot(), &[0.1, 0.2]);
    c.begin();
    assert_eq!(c.qdot(), &[0.0, 0.0]);
    // J = [2 0], ẋ = 1 → q̇ = (0.5, 0), P = diag(0, 1)
    let s = c
        .add(&Level::reference(1, &[2.0, 0.0], &[1.0], &[1.0]))
        .expect("valid");
    assert!(amax_diff(c.qdot(), &[0.5, 0.0]) < 1e-15);
    assert!(amax_diff(c.projector(), &[0.0, 0.0, 0.0, 1.0]) < 1e-15);
    assert_eq!(s.rank, 1);
    assert!((s.min_singular - 2.0).abs() < 1e-15);
    assert!(s.residual < 1e-15);
    // over-determined second level: 3 rows on the 1 remaining DoF, least squares in it
    // J = [[1,1],[0,2],[5,3]], ẋ = (1, 1, 1): r = ẋ − J q̇ = (0.5, 1, −1.5), X = J P = columns (0, (1,2,3))
    let j = [1.0, 1.0, 0.0, 2.0, 5.0, 3.0];
    let s = c
        .add(&Level::reference(3, &j, &[1.0, 1.0, 1.0], &[1.0; 3]))
        .expect("valid");
    let y = (0.5 * 1.0 + 1.0 * 2.0 - 1.5 * 3.0) / 14.0;
    assert!(amax_diff(c.qdot(), &[0.5, y]) < 1e-14, "{:?}", c.qdot());
    let res: f64 = [0.5 - y, 1.0 - 2.0 * y, -1.5 - 3.0 * y]
        .iter()
        .map(|e| e * e)
        .sum::<f64>()
        .sqrt();
    assert!((s.residual - res).abs() < 1e-14);
    assert_eq!(s.rank, 1);
    assert!(
        s.min_singular < 1e-12,
        "min of min(3, 2) singular values is 0"
    );
    assert!(amax_diff(c.projector(), &[0.0; 4]) < 1e-14);
    // a half-active row: residual weighted by a
    let mut c = Composer::new(1, 1, cfg);
    let s = c
        .add(&Level::reference(1, &[1.0], &[1.0], &[0.5]))
        .expect("valid");
    // X̃ = √0.5 ≥ σ_thr: q̇ = σ⁺ a^{3/2} ẋ = a ẋ / J = 0.5
    assert!((c.qdot()[0] - 0.5).abs() < 1e-15);
    assert!((s.residual - 0.25).abs() < 1e-15);
    assert!((c.projector()[0] - 0.5).abs() < 1e-15);
}

#[test]
fn joint_limit_task_holds_a_joint_at_its_limit_against_lower_tasks() {
    let lim = franka_panda_limits();
    let n = lim.dof();
    let mut q = vec![0.0, 0.0, 0.0, -1.5, 0.0, 1.8, 0.0];
    q[0] = lim.q_max[0]; // joint 1 at its upper limit
    let (mut j, mut r, mut a) = (vec![0.0; n * n], vec![0.0; n], vec![0.0; n]);
    let rows = joint_limit_level(&lim, &q, &mut j, &mut r, &mut a);
    let mut c = Composer::new(n, n, ComposerConfig::default());
    c.add(&Level::reference(rows, &j, &r, &a)).expect("limits");
    // lower task: drive joint 1 outward hard, plus something else
    let jt = [
        1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    ];
    c.add(&Level::reference(2, &jt, &[1.0, 0.3], &[1.0, 1.0]))
        .expect("task");
    assert!(
        (c.qdot()[0] - r[0]).abs() < 1e-12,
        "joint 1 follows the limit task: {:?}",
        c.qdot()
    );
    assert!(c.qdot()[0] < 0.0);
    assert!((c.qdot()[1] - 0.3).abs() < 1e-12, "other joints free");
}

/// Rows with activation 0 have no effect: a level with extra inactive rows
/// (whatever their Jacobian and reference) gives exactly the q̇, projector and
/// rank of the same level without them.
#[test]
fn inactive_rows_change_nothing() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let n = 7;
    for _ in 0..50 {
        let top: Vec<f64> = (0..2 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let j: Vec<f64> = (0..3 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let x: Vec<f64> = (0..3).map(|_| rng.random_range(-0.1..0.1)).collect();
        let a: Vec<f64> = (0..3).map(|_| rng.random_range(0.01..1.0)).collect();
        // The same three rows interleaved with two inactive ones.
        let junk: Vec<f64> = (0..n).map(|_| rng.random_range(-10.0..10.0)).collect();
        let mut j5 = Vec::new();
        j5.extend_from_slice(&junk);
        j5.extend_from_slice(&j[..2 * n]);
        j5.extend_from_slice(&junk);
        j5.extend_from_slice(&j[2 * n..]);
        let x5 = [3.0, x[0], x[1], -7.0, x[2]];
        let a5 = [0.0, a[0], a[1], 0.0, a[2]];
        let run = |jac: &[f64], xr: &[f64], act: &[f64], rows: usize| {
            let mut c = Composer::new(n, 5, ComposerConfig::default());
            c.add(&Level::reference(2, &top, &[0.02, -0.01], &[1.0, 0.5]))
                .unwrap();
            let s = c.add(&Level::reference(rows, jac, xr, act)).unwrap();
            (c.qdot().to_vec(), c.projector().to_vec(), s)
        };
        let (q3, p3, s3) = run(&j, &x, &a, 3);
        let (q5, p5, s5) = run(&j5, &x5, &a5, 5);
        assert_eq!(q3, q5);
        assert_eq!(p3, p5);
        assert_eq!(s3.rank, s5.rank);
        assert_eq!(s3.residual, s5.residual);
        assert_eq!(s5.min_singular, 0.0, "inactive rows have singular value 0");
    }
}
