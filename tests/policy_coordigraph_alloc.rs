//! CoordigraphPolicy's forward and backward passes allocate nothing once the workspace has seen the largest
//! batch (`Par::Seq`), for both torque heads, both `gram_norm` modes and the ablation.
//!
//! Counted with dhat's heap-testing mode as this test binary's global allocator; a single #[test] so no other
//! test thread allocates during the measurement.

#[path = "suite/synthetic_graphs/mod.rs"]
mod synthetic_graphs;

use std::sync::Arc;

use coordigraph::nn::init::{gaussian, rng};
use coordigraph::policy::config::{CoordigraphConfig, GramNorm, OutputNetworks, TorqueHead};
use coordigraph::policy::{CoordigraphPolicy, OutputGrads, Policy};
use faer::Par;
use synthetic_graphs::{centipede, features};

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

#[test]
fn forward_and_backward_are_allocation_free() {
    let _profiler = dhat::Profiler::builder().testing().build();
    let m = Arc::new(centipede(6));
    let small = CoordigraphConfig {
        hidden: 16,
        node_hidden: 12,
        network: vec![16],
        matrix_embedding: 9,
        propagation_steps: 3,
        ..CoordigraphConfig::default()
    };
    let configs = [
        small.clone(),
        CoordigraphConfig {
            torque: TorqueHead::Axis,
            output: OutputNetworks::Separate,
            ..small.clone()
        },
        CoordigraphConfig {
            gram_norm: GramNorm::Output,
            ..small.clone()
        },
        CoordigraphConfig {
            torque: TorqueHead::Axis,
            gram_norm: GramNorm::Output,
            ..small.clone()
        },
        CoordigraphConfig {
            subequivariant: false,
            directionality: false,
            ..small
        },
    ];
    let batch = 24;
    for config in configs {
        let p = CoordigraphPolicy::new(&config, m.clone(), -0.5).unwrap();
        let params = p.new_params::<f32>(&mut rng(1));
        let mut grads = params.zeros_like();
        let x = features(&m.feature_layout(), batch, 2)
            .as_ref()
            .map(|&v| v as f32);
        let c_mean = gaussian::<f32>(batch, p.action_dim(), 1.0, &mut rng(3));
        let c_value = gaussian::<f32>(batch, 1, 1.0, &mut rng(4));
        let c_ls = gaussian::<f32>(1, p.action_dim(), 1.0, &mut rng(5));
        let mut ws = p.workspace::<f32>(batch);
        let mut step = |rows: usize| {
            let x = x.as_ref().subrows(0, rows);
            let out = p.forward(&params, &mut ws, x, Par::Seq);
            let sum = out.mean[(0, 0)] + out.value[(0, 0)];
            grads.fill_zero();
            let dout = OutputGrads {
                mean: c_mean.as_ref().subrows(0, rows),
                log_std: c_ls.as_ref(),
                value: c_value.as_ref().subrows(0, rows),
            };
            p.backward(&params, &mut grads, &mut ws, x, dout, Par::Seq);
            sum + grads.as_slice()[0]
        };

        // The counter works: one Vec is one block.
        let probe = dhat::HeapStats::get();
        drop(std::hint::black_box(vec![0u8; 16]));
        assert_eq!(dhat::HeapStats::get().total_blocks, probe.total_blocks + 1);

        step(batch);
        let before = dhat::HeapStats::get();
        let mut total = 0.0;
        for rows in [batch, 5, 1, batch, 13] {
            total += step(rows);
        }
        let after = dhat::HeapStats::get();
        assert!(total.is_finite());
        assert_eq!(
            after.total_blocks - before.total_blocks,
            0,
            "{:?} torque, subequivariant {}, gram_norm {:?}: the hot path allocated {} blocks ({} bytes)",
            config.torque,
            config.subequivariant,
            config.gram_norm,
            after.total_blocks - before.total_blocks,
            after.total_bytes - before.total_bytes
        );
    }
}
