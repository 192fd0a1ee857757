//! NervenetPolicy's forward and backward allocate nothing once its workspace has seen the largest batch
//! (`Par::Seq`), for full and smaller batches, with and without root-skip edges.
//!
//! Counted with dhat's heap-testing mode as this test binary's global allocator; a single #[test] so no other
//! test thread allocates during the measurement.

#[path = "suite/synthetic_graphs/mod.rs"]
mod synthetic_graphs;

use std::sync::Arc;

use coordigraph::nn::init::{gaussian, rng};
use coordigraph::policy::config::{NervenetConfig, OutputNetworks};
use coordigraph::policy::{NervenetPolicy, OutputGrads, Policy};
use faer::Par;
use synthetic_graphs::{centipede, features};

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

#[test]
fn forward_and_backward_are_allocation_free_after_warm_up() {
    let _profiler = dhat::Profiler::builder().testing().build();
    let m = Arc::new(centipede(6));
    let batch = 32;
    for (output, root_skip) in [
        (OutputNetworks::Shared, false),
        (OutputNetworks::Separate, true),
    ] {
        let config = NervenetConfig {
            hidden: 16,
            type_embedding: 4,
            node_hidden: 8,
            network: vec![8, 8],
            output,
            root_skip,
            propagation_steps: 3,
            ..NervenetConfig::default()
        };
        let p = NervenetPolicy::new(&config, m.clone(), -0.5).unwrap();
        let params = p.new_params::<f32>(&mut rng(1));
        let mut grads = params.zeros_like();
        let x = features(&m.feature_layout(), batch, 2)
            .as_ref()
            .map(|&v| v as f32);
        let c_mean = gaussian::<f32>(batch, p.action_dim(), 1.0, &mut rng(3));
        let c_value = gaussian::<f32>(batch, 1, 1.0, &mut rng(4));
        let c_ls = gaussian::<f32>(1, p.action_dim(), 1.0, &mut rng(5));
        // Built for a small batch: the first full batch grows it.
        let mut ws = p.workspace::<f32>(4);
        let mut step = |rows: usize| {
            let input = x.as_ref().subrows(0, rows);
            let out = p.forward(&params, &mut ws, input, Par::Seq);
            let value = out.value[(0, 0)];
            let dout = OutputGrads {
                mean: c_mean.as_ref().subrows(0, rows),
                log_std: c_ls.as_ref(),
                value: c_value.as_ref().subrows(0, rows),
            };
            p.backward(&params, &mut grads, &mut ws, input, dout, Par::Seq);
            value
        };

        // The counter works: one Vec is one block.
        let probe = dhat::HeapStats::get();
        drop(std::hint::black_box(vec![0u8; 16]));
        assert_eq!(dhat::HeapStats::get().total_blocks, probe.total_blocks + 1);

        step(batch);
        let before = dhat::HeapStats::get();
        let mut total = 0.0;
        for rows in [batch, 7, 1, batch, 20] {
            total += step(rows);
        }
        let after = dhat::HeapStats::get();
        assert!(total.is_finite());
        assert_eq!(
            after.total_blocks - before.total_blocks,
            0,
            "NerveNet ({output:?}, root_skip {root_skip}) allocated {} blocks ({} bytes) after warm-up",
            after.total_blocks - before.total_blocks,
            after.total_bytes - before.total_bytes
        );
    }
}
