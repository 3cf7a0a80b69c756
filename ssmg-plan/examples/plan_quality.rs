//! Quality and speed report of the visit-order solvers on random instances: points in
//! a 30 m square, beliefs uniform in [0, 10], softmax with tau = 2, the start a random
//! point. N is the number of candidates (the start not counted).
//!
//! `cargo run --release -p ssmg-plan --example plan_quality [INSTANCES_PER_N]`

use std::time::Instant;

use ssmg_plan::testing::random_instance as instance;
use ssmg_plan::{Auto, Exact, LongHorizon, TwoOpt, VisitOrderSolver};

fn main() {
    let per_n: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200);
    println!(
        "| N | instances | two-opt (paper) mean gap | two-opt worst | lhp mean gap | lhp worst | auto mean gap | auto worst |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for n in 8..=13 {
        let mut gaps: [Vec<f64>; 3] = Default::default();
        for seed in 0..per_n {
            let p = instance(n, seed * 1000 + n as u64);
            let Ok(opt) = Exact.solve_default(&p) else {
                continue;
            };
            let solvers: [&dyn VisitOrderSolver; 3] =
                [&TwoOpt, &LongHorizon::default(), &Auto::default()];
            for (k, s) in solvers.iter().enumerate() {
                if let Ok(sol) = s.solve_default(&p) {
                    gaps[k].push(sol.expected_cost / opt.expected_cost - 1.0);
                }
            }
        }
        let stat = |g: &[f64]| {
            (
                100.0 * g.iter().sum::<f64>() / g.len() as f64,
                100.0 * g.iter().copied().fold(0.0, f64::max),
            )
        };
        let [a, b, c] = [stat(&gaps[0]), stat(&gaps[1]), stat(&gaps[2])];
        println!(
            "| {n} | {per_n} | {:.2} % | {:.1} % | {:.3} % | {:.2} % | {:.3} % | {:.2} % |",
            a.0, a.1, b.0, b.1, c.0, c.1
        );
    }
    println!();
    println!("| solver | N = 200, median of 21 instances |");
    println!("| --- | --- |");
    let solvers: [(&str, &dyn VisitOrderSolver); 3] = [
        ("two-opt", &TwoOpt),
        ("lhp", &LongHorizon::default()),
        ("auto", &Auto::default()),
    ];
    for (name, s) in solvers {
        let mut times: Vec<f64> = (0..21)
            .map(|seed| {
                let p = instance(200, 77 + seed);
                let t = Instant::now();
                let _ = std::hint::black_box(s.solve_default(&p));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        println!("| {name} | {:.2} ms |", times[10]);
    }
}
