//! FDAT-shaped box QP (n = 210 excitations, m = 15 tracked velocities), cold and warm-started.
//!
//! `cargo bench -p artisynth-sim --bench fdat_qp -- --warm-up-time 1 --measurement-time 3`

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::qp::{solve_dense, solve_low_rank, LowRankHessian, LowRankWeight, QpOptions};

const M: usize = 15;
const N: usize = 210;
const W_U: f64 = 1.0;
const W_R: f64 = 0.01;
const W_D: f64 = 1e-4;
const H: f64 = 0.01;

/// Velocity Jacobian with mixed signs and magnitudes, 40 % zeros.
fn jacobian(rng: &mut ChaCha8Rng) -> DMatrix<f64> {
    DMatrix::from_fn(M, N, |_, _| {
        if rng.random::<f64>() < 0.4 {
            0.0
        } else {
            let s = if rng.random::<bool>() { 1.0 } else { -1.0 };
            s * 10f64.powf(rng.random_range(-2.5..0.5))
        }
    })
}

/// `g = -2 w_u Aᵀ b - 2 (w_d / h) a_prev` for a random reachable-ish target.
fn linear_term(rng: &mut ChaCha8Rng, a: &DMatrix<f64>, a_prev: &DVector<f64>) -> DVector<f64> {
    let target = DVector::from_fn(N, |_, _| rng.random_range(-1.0..2.0));
    let b = a * target * rng.random_range(0.5..2.0);
    -(a.transpose() * b) * (2.0 * W_U) - a_prev * (2.0 * W_D / H)
}

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let a = jacobian(&mut rng);
    let a_prev = DVector::from_fn(N, |_, _| rng.random::<f64>());
    let g = linear_term(&mut rng, &a, &a_prev);
    let d = DVector::from_element(N, 2.0 * (W_D / H + W_R));
    let w = LowRankWeight::Scalar(2.0 * W_U);
    let lo = DVector::zeros(N);
    let hi = DVector::from_element(N, 1.0);
    let opts = QpOptions::default();

    let cold = solve_low_rank(&d, &a, w, &g, &lo, &hi, &opts, None).expect("solvable");
    // The next step's problem: Jacobian and targets drift by about 1 %.
    let a2 = a.map(|v| v * (1.0 + 0.01 * rng.random_range(-1.0..1.0)));
    let g2 = &g + DVector::from_fn(N, |_, _| 0.01 * g.amax() * rng.random_range(-1.0..1.0));
    let next_cold = solve_low_rank(&d, &a2, w, &g2, &lo, &hi, &opts, None).expect("solvable");
    let next_warm =
        solve_low_rank(&d, &a2, w, &g2, &lo, &hi, &opts, Some(&cold.active)).expect("solvable");
    let count = |s: sim::qp::VarState| cold.active.iter().filter(|v| **v == s).count();
    eprintln!(
        "free {}, lower {}, upper {}; iterations: cold {}, same-problem warm {}, \
         next-step cold {}, next-step warm {}",
        count(sim::qp::VarState::Free),
        count(sim::qp::VarState::AtLower),
        count(sim::qp::VarState::AtUpper),
        cold.iterations,
        solve_low_rank(&d, &a, w, &g, &lo, &hi, &opts, Some(&cold.active))
            .expect("solvable")
            .iterations,
        next_cold.iterations,
        next_warm.iterations,
    );

    // Noise-robust figures: the fastest of 20 batches of 200 solves.
    let min_time = |f: &dyn Fn()| {
        (0..20)
            .map(|_| {
                let t = std::time::Instant::now();
                for _ in 0..200 {
                    f();
                }
                t.elapsed().as_secs_f64() / 200.0
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut reuse = LowRankHessian::new(&d, &a, w).expect("valid");
    eprintln!(
        "min-of-batches: cold {:.1} us, warm same {:.1} us, warm next {:.1} us, \
         set+solve reusing workspaces cold {:.1} us, Hessian setup alone {:.1} us",
        1e6 * min_time(&|| {
            black_box(solve_low_rank(&d, &a, w, &g, &lo, &hi, &opts, None).ok());
        }),
        1e6 * min_time(&|| {
            black_box(solve_low_rank(&d, &a, w, &g, &lo, &hi, &opts, Some(&cold.active)).ok());
        }),
        1e6 * min_time(&|| {
            black_box(solve_low_rank(&d, &a2, w, &g2, &lo, &hi, &opts, Some(&cold.active)).ok());
        }),
        1e6 * {
            let cell = std::cell::RefCell::new(&mut reuse);
            min_time(&|| {
                let mut h = cell.borrow_mut();
                h.set(&d, &a, w).expect("valid");
                black_box(
                    h.solve(g.as_slice(), lo.as_slice(), hi.as_slice(), &opts, None)
                        .ok(),
                );
            })
        },
        1e6 * min_time(&|| {
            black_box(LowRankHessian::new(&d, &a, w).ok());
        }),
    );

    let mut group = c.benchmark_group("fdat_qp_n210_m15");
    group.bench_function("low_rank_cold", |b| {
        b.iter(|| solve_low_rank(&d, black_box(&a), w, black_box(&g), &lo, &hi, &opts, None))
    });
    group.bench_function("low_rank_warm_same_problem", |b| {
        b.iter(|| {
            solve_low_rank(
                &d,
                black_box(&a),
                w,
                black_box(&g),
                &lo,
                &hi,
                &opts,
                Some(&cold.active),
            )
        })
    });
    group.bench_function("low_rank_warm_next_step", |b| {
        b.iter(|| {
            solve_low_rank(
                &d,
                black_box(&a2),
                w,
                black_box(&g2),
                &lo,
                &hi,
                &opts,
                Some(&cold.active),
            )
        })
    });
    let mut hd = a.transpose() * &a * (2.0 * W_U);
    for i in 0..N {
        hd[(i, i)] += d[i];
    }
    let hd = (&hd + hd.transpose()) * 0.5;
    group.bench_function("dense_cold", |b| {
        b.iter(|| solve_dense(black_box(&hd), black_box(&g), &lo, &hi, &opts, None))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
