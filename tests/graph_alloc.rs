//! Observing graph features allocates nothing: an `ObservedEnv` step (simulation plus `GraphObserver::observe`) and
//! the grouped normaliser's update and normalisation, once warmed up.
//!
//! Counted with dhat's heap-testing mode as this test binary's global allocator; a single #[test] so no other
//! test thread allocates during the measurement.

use std::sync::Arc;

use coordigraph::envs::{env_rng, EnvMaker, Observer};
use coordigraph::graph::GraphObserver;
use coordigraph::ppo::normalize::ObsNormalizer;

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

#[test]
fn observing_and_normalising_graph_features_is_allocation_free() {
    let _profiler = dhat::Profiler::builder().testing().build();

    let plain = EnvMaker::new("centipede_four");
    let observer = Arc::new(GraphObserver::for_maker(&plain).unwrap());
    let mut env = plain.with_observer(observer.clone()).build().unwrap();
    let spec = env.spec().clone();
    let mut obs = vec![0.0; spec.obs_dim];
    let mut rng = env_rng(0, 0);
    env.reset(&mut rng, &mut obs).unwrap();
    let action = vec![0.3; spec.action_dim];
    let mut norm =
        ObsNormalizer::with_groups(spec.obs_dim, spec.obs_groups.as_ref(), 10.0, true).unwrap();
    let mut normalized = vec![0.0f32; spec.obs_dim];
    let mut step = |env: &mut Box<dyn coordigraph::envs::Env>| {
        env.step(&action, &mut obs).unwrap();
        norm.update(&obs);
        norm.normalize_into(&obs, &mut normalized);
    };
    step(&mut env);

    // The counter sees allocations at all.
    let probe = dhat::HeapStats::get();
    drop(std::hint::black_box(vec![0u8; 16]));
    assert_eq!(dhat::HeapStats::get().total_blocks, probe.total_blocks + 1);

    let before = dhat::HeapStats::get();
    for _ in 0..50 {
        step(&mut env);
    }
    let after = dhat::HeapStats::get();
    assert!(normalized.iter().all(|x| x.is_finite()));
    assert_eq!(
        after.total_blocks,
        before.total_blocks,
        "{} allocations in 50 observed steps of {}",
        after.total_blocks - before.total_blocks,
        observer.describe()
    );
}
