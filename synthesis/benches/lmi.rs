//! Synthesis and certification on synthetic problems of the paper's size (n = 8 and
//! n = 10 spring-dampers, 6 exogenous outputs, 9 poses, fixed seed). Run with
//! `OPENBLAS_NUM_THREADS=1 cargo bench -p trocar-synthesis --bench lmi`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use trocar_synthesis::synthetic::random_poses;
use trocar_synthesis::{GammaMode, SynthesisSpec, Weight, certify, synthesize};

fn spec() -> SynthesisSpec {
    SynthesisSpec {
        w1: Weight::Scalar(20.0),
        gamma: GammaMode::Fixed(1.0),
        ..SynthesisSpec::default()
    }
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("lmi");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(30));
    g.warm_up_time(Duration::from_secs(1));
    for n in [8usize, 10] {
        let poses = random_poses(n, 6, 9, 2024);
        let Ok(res) = synthesize(&poses, &spec()) else {
            eprintln!("synthetic problem n = {n} did not synthesize; skipped");
            continue;
        };
        eprintln!(
            "n = {n}: {} iterations, solver {:.3} s, total {:.3} s",
            res.solver.iterations, res.solver.solve_time_s, res.solver.total_time_s
        );
        g.bench_function(format!("synthesize_n{n}_9poses"), |b| {
            b.iter(|| synthesize(black_box(&poses), &spec()))
        });
        g.bench_function(format!("certify_n{n}_9poses"), |b| {
            b.iter(|| {
                certify(
                    black_box(&poses),
                    &res.k,
                    &res.c,
                    &Weight::Scalar(20.0),
                    &Weight::Scalar(0.0),
                    1.0,
                    Some(1000.0),
                )
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
