//! A planner input (JSON, as `ssmg plan --input` reads it), solved.
#![no_main]

use ssmg_plan::{Budget, PlanRequest};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Ok(req) = serde_json::from_slice::<PlanRequest>(data) else {
        return;
    };
    // Large problems are valid but slow: the fuzzer looks for crashes, not timeouts.
    if req.dist.len() > 24 {
        return;
    }
    if let Ok((problem, solver, _)) = req.problem()
        && let Ok(sol) = solver.solve(&problem, &Budget::default())
    {
        assert!(sol.expected_cost.is_finite(), "{}", sol.expected_cost);
        assert_eq!(sol.order.first(), Some(&req.start));
    }
});
