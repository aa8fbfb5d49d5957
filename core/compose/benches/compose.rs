//! Composer cost: the paper's 3-task stack against a plain nalgebra SVD pseudo-inverse chain
//! computing the same thing, and a sweep over the number of tasks and DoF.
//!
//! Run with `cargo bench -p priostack-engine --bench compose`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, DVector};
use priostack_compose::{Composer, ComposerConfig, Level};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random(rng: &mut ChaCha8Rng, len: usize) -> Vec<f64> {
    (0..len).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// The paper's stack at 7 DoF: contact (2 rows, gradient), trajectory (3), obstacle (2).
struct Paper {
    hc: Vec<f64>,
    v: Vec<f64>,
    je: Vec<f64>,
    xe: Vec<f64>,
    hd: Vec<f64>,
    xd: Vec<f64>,
}

impl Paper {
    fn new() -> Paper {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let hc = random(&mut rng, 2 * 7);
        let f = [600.0, 900.0];
        let v = (0..7)
            .map(|k| 5e-6 * (hc[k] * f[0] + hc[7 + k] * f[1]))
            .collect();
        Paper {
            hc,
            v,
            je: random(&mut rng, 3 * 7),
            xe: vec![0.01, -0.02, 0.005],
            hd: random(&mut rng, 2 * 7),
            xd: vec![-0.016, -0.03],
        }
    }

    fn composer(&self, c: &mut Composer) -> f64 {
        c.begin();
        let one = [1.0; 3];
        c.add(&Level::gradient(2, &self.hc, &self.v, &one[..2]))
            .expect("contact");
        c.add(&Level::reference(3, &self.je, &self.xe, &one))
            .expect("trajectory");
        c.add(&Level::reference(2, &self.hd, &self.xd, &one[..2]))
            .expect("obstacle");
        c.qdot()[0]
    }

    /// Eq. 6, 11, 19 with the recursive projector, with nalgebra's SVD every cycle.
    fn nalgebra(&self) -> DVector<f64> {
        let n = 7;
        let hc = DMatrix::from_row_slice(2, n, &self.hc);
        let je = DMatrix::from_row_slice(3, n, &self.je);
        let hd = DMatrix::from_row_slice(2, n, &self.hd);
        let mut q = DVector::from_column_slice(&self.v);
        let mut p = DMatrix::identity(n, n) - pinv(&hc) * &hc;
        let x = &je * &p;
        let xp = pinv(&x);
        q += &xp * (DVector::from_column_slice(&self.xe) - &je * &q);
        p -= &xp * &x;
        let x = &hd * &p;
        q += pinv(&x) * (DVector::from_column_slice(&self.xd) - &hd * &q);
        q
    }
}

fn pinv(m: &DMatrix<f64>) -> DMatrix<f64> {
    m.clone().pseudo_inverse(1e-9).expect("pseudo-inverse")
}

fn paper(c: &mut Criterion) {
    let paper = Paper::new();
    let mut composer = Composer::new(7, 3, ComposerConfig::default());
    // same answer (the stack is well conditioned), so the comparison is like for like
    paper.composer(&mut composer);
    let reference = paper.nalgebra();
    let diff = composer
        .qdot()
        .iter()
        .zip(reference.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        diff < 1e-9,
        "composer and nalgebra chain disagree by {diff}"
    );

    let mut g = c.benchmark_group("paper_3_tasks_7dof");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500))
        .sample_size(30);
    g.bench_function("priostack_composer", |b| {
        b.iter(|| black_box(paper.composer(black_box(&mut composer))))
    });
    g.bench_function("nalgebra_svd_chain", |b| {
        b.iter(|| black_box(black_box(&paper).nalgebra()))
    });
    g.finish();
}

fn sweep(c: &mut Criterion) {
    let rows = 2;
    let mut g = c.benchmark_group("sweep_tasks_x_dof");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(300))
        .sample_size(30);
    for dof in [7usize, 14, 30] {
        let mut rng = ChaCha8Rng::seed_from_u64(dof as u64);
        let tasks: Vec<(Vec<f64>, Vec<f64>)> = (0..10)
            .map(|_| (random(&mut rng, rows * dof), random(&mut rng, rows)))
            .collect();
        let act = vec![1.0; rows];
        let mut composer = Composer::new(dof, rows, ComposerConfig::default());
        for k in 1..=10 {
            g.bench_with_input(
                BenchmarkId::new(format!("{dof}dof_{rows}rows_per_task"), k),
                &k,
                |b, &k| {
                    b.iter(|| {
                        composer.begin();
                        for (j, x) in &tasks[..k] {
                            composer
                                .add(&Level::reference(rows, j, x, &act))
                                .expect("valid");
                        }
                        black_box(composer.qdot()[0])
                    })
                },
            );
        }
    }
    g.finish();
}

criterion_group!(benches, paper, sweep);
criterion_main!(benches);
