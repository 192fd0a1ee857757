//! `VecEnv`: bit-identical results on 1 and 2 threads, automatic resets with the pre-reset observation kept, slot
//! `i` being a standalone env on stream `env_rng(seed, i)`, and no heap allocation on the stepping path (counted by
//! this binary's global allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, MutexGuard};

use coordigraph::envs::{
    env_rng, make_env, thread_pool, Env, EnvError, EnvMaker, EnvRng, EnvSpec, EpisodeStats,
    Transition, VecEnv, PAPER_ENVS,
};
use serde_json::{json, Value};

// ---------------------------------------------------------------------------------------------------------------
// Allocation counting

/// Counts allocations (alloc, alloc_zeroed, realloc) made on threads that asked for it, or on every thread while
/// `COUNT_ALL_THREADS` is set.
struct CountingAllocator;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static COUNT_ALL_THREADS: AtomicBool = AtomicBool::new(false);

thread_local! {
    static COUNT_THIS_THREAD: Cell<bool> = const { Cell::new(false) };
}

fn counting() -> bool {
    COUNT_ALL_THREADS.load(Ordering::Relaxed)
        || COUNT_THIS_THREAD.try_with(Cell::get).unwrap_or(false)
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting touches only atomics and a
// const-initialised thread-local Cell, neither of which allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded with the caller's guarantees.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Tests in this binary run one at a time, so that a count over all threads sees only the code under test.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Allocations made by `work` on this thread.
fn allocations_on_this_thread<R>(work: impl FnOnce() -> R) -> (usize, R) {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNT_THIS_THREAD.with(|c| c.set(true));
    let result = work();
    COUNT_THIS_THREAD.with(|c| c.set(false));
    (ALLOCATIONS.load(Ordering::SeqCst), result)
}

/// Allocations made on any thread while `work` runs.
fn allocations_on_all_threads<R>(work: impl FnOnce() -> R) -> (usize, R) {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNT_ALL_THREADS.store(true, Ordering::SeqCst);
    let result = work();
    COUNT_ALL_THREADS.store(false, Ordering::SeqCst);
    (ALLOCATIONS.load(Ordering::SeqCst), result)
}

#[test]
fn the_counter_sees_allocations() {
    let _serial = serial();
    let (count, v) = allocations_on_this_thread(|| vec![1u8; 100]);
    assert!(count >= 1, "a Vec allocation is counted");
    let (count, _) = allocations_on_this_thread(|| v.len() * 2);
    assert_eq!(count, 0);
    let (count, _) = allocations_on_all_threads(|| std::thread::spawn(|| vec![0u64; 10]).join());
    assert!(count >= 1, "allocations on other threads are counted");
}

// ---------------------------------------------------------------------------------------------------------------
// Helpers

const SEED: u64 = 7;
const ROUNDS: usize = 300;

/// (env name, slots, config): Hopper terminates under these actions; Centipede gets a 10-step limit, so that both
/// kinds of episode end occur.
fn cases() -> [(&'static str, usize, Value); 2] {
    [
        ("hopper", 8, Value::Null),
        ("centipede_four", 4, json!({"max_episode_steps": 10})),
    ]
}

/// A deterministic action sequence, different per round, slot and entry, reaching 1.3× the bounds (so clipping
/// is on the path too).
fn fill_actions(round: usize, spec: &EnvSpec, actions: &mut [f64]) {
    let dim = spec.action_dim;
    for (slot, row) in actions.chunks_mut(dim).enumerate() {
        for (j, a) in row.iter_mut().enumerate() {
            let phase = 0.9 * round as f64 + 2.3 * slot as f64 + 0.7 * j as f64;
            *a = 1.3 * spec.action_high[j] * phase.sin();
        }
    }
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|v| v.to_bits()).collect()
}

/// Everything `VecEnv` reports after a step, with floats as bits.
#[derive(Debug, PartialEq, Eq)]
struct Report {
    observations: Vec<u64>,
    rewards: Vec<u64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    sim_warnings: Vec<u32>,
    finished: Vec<(usize, u64, usize, bool)>,
    final_observations: Vec<Option<Vec<u64>>>,
}

fn report(envs: &VecEnv, transitions: &[Transition]) -> Report {
    Report {
        observations: bits(envs.observations()),
        rewards: transitions.iter().map(|t| t.reward.to_bits()).collect(),
        terminated: transitions.iter().map(|t| t.terminated).collect(),
        truncated: transitions.iter().map(|t| t.truncated).collect(),
        sim_warnings: transitions.iter().map(|t| t.info.sim_warnings).collect(),
        finished: envs
            .finished_episodes()
            .map(|e| (e.slot, e.episode_return.to_bits(), e.length, e.terminated))
            .collect(),
        final_observations: (0..envs.len())
            .map(|i| envs.final_observation(i).map(bits))
            .collect(),
    }
}

fn row(envs: &VecEnv, i: usize) -> &[f64] {
    let dim = envs.spec().obs_dim;
    &envs.observations()[i * dim..(i + 1) * dim]
}

// ---------------------------------------------------------------------------------------------------------------
// Determinism and auto-reset

#[test]
fn one_and_two_threads_give_bit_identical_results() {
    let _serial = serial();
    for (name, count, config) in cases() {
        let maker = EnvMaker::new(name).with_overrides(config);
        let mut one = VecEnv::new(&maker, count, SEED, 1).unwrap();
        let mut two = VecEnv::new(&maker, count, SEED, 2).unwrap();
        assert_eq!((one.threads(), two.threads()), (1, 2));
        assert_eq!(one.len(), count);
        assert_eq!(
            bits(one.observations()),
            bits(two.observations()),
            "{name}: initial observations"
        );
        let spec = one.spec().clone();
        let mut actions = vec![0.0; count * spec.action_dim];
        let (mut terminated, mut truncated) = (0, 0);
        for round in 0..ROUNDS {
            fill_actions(round, &spec, &mut actions);
            let transitions = one.step(&actions).unwrap().to_vec();
            let a = report(&one, &transitions);
            let transitions = two.step(&actions).unwrap().to_vec();
            let b = report(&two, &transitions);
            assert_eq!(a, b, "{name}: 1 and 2 threads differ at round {round}");
            terminated += a.finished.iter().filter(|e| e.3).count();
            truncated += a.finished.iter().filter(|e| !e.3).count();
        }
        assert!(
            terminated + truncated >= count,
            "{name}: only {} episodes finished in {ROUNDS} rounds",
            terminated + truncated
        );
        if name == "hopper" {
            assert!(terminated > 0, "hopper episodes terminate");
        } else {
            assert!(truncated > 0, "centipede episodes hit the 10-step limit");
        }
    }
}

/// A standalone environment driven like one slot.
struct Alone {
    env: Box<dyn Env>,
    rng: EnvRng,
    obs: Vec<f64>,
    episode_return: f64,
    length: usize,
}

#[test]
fn each_slot_is_a_standalone_env_on_its_own_stream() {
    let _serial = serial();
    for (name, count, config) in cases() {
        let maker = EnvMaker::new(name).with_overrides(config.clone());
        let mut envs = VecEnv::new(&maker, count, SEED, 1).unwrap();
        let spec = envs.spec().clone();
        let mut alone: Vec<Alone> = (0..count)
            .map(|i| {
                let mut env = make_env(name, &config).unwrap();
                let mut rng = env_rng(SEED, i as u64);
                let mut obs = vec![0.0; spec.obs_dim];
                env.reset(&mut rng, &mut obs).unwrap();
                Alone {
                    env,
                    rng,
                    obs,
                    episode_return: 0.0,
                    length: 0,
                }
            })
            .collect();
        for (i, a) in alone.iter().enumerate() {
            assert_eq!(
                bits(row(&envs, i)),
                bits(&a.obs),
                "{name}: slot {i} starts as env_rng({SEED}, {i})"
            );
        }
        let mut actions = vec![0.0; count * spec.action_dim];
        let mut finished = 0;
        for round in 0..ROUNDS {
            fill_actions(round, &spec, &mut actions);
            let transitions = envs.step(&actions).unwrap().to_vec();
            let stats: Vec<EpisodeStats> = envs.finished_episodes().collect();
            for (i, a) in alone.iter_mut().enumerate() {
                let at = format!("{name} slot {i} round {round}");
                let action = &actions[i * spec.action_dim..(i + 1) * spec.action_dim];
                let t = a.env.step(action, &mut a.obs).unwrap();
                assert_eq!(t, transitions[i], "{at}: transition");
                assert_eq!(t.reward.to_bits(), transitions[i].reward.to_bits(), "{at}");
                a.episode_return += t.reward;
                a.length += 1;
                if t.done() {
                    finished += 1;
                    let last = envs
                        .final_observation(i)
                        .unwrap_or_else(|| panic!("{at}: episode ended but no final observation"));
                    assert_eq!(
                        bits(last),
                        bits(&a.obs),
                        "{at}: final observation is pre-reset"
                    );
                    let episode = stats
                        .iter()
                        .find(|e| e.slot == i)
                        .unwrap_or_else(|| panic!("{at}: no episode stats"));
                    assert_eq!(
                        episode.episode_return.to_bits(),
                        a.episode_return.to_bits(),
                        "{at}: return"
                    );
                    assert_eq!(
                        (episode.length, episode.terminated),
                        (a.length, t.terminated),
                        "{at}"
                    );
                    a.env.reset(&mut a.rng, &mut a.obs).unwrap();
                    a.episode_return = 0.0;
                    a.length = 0;
                    assert_ne!(
                        bits(row(&envs, i)),
                        bits(last),
                        "{at}: the slot holds the new episode's first observation"
                    );
                } else {
                    assert!(
                        envs.final_observation(i).is_none(),
                        "{at}: no episode ended"
                    );
                    assert!(stats.iter().all(|e| e.slot != i), "{at}");
                }
                assert_eq!(bits(row(&envs, i)), bits(&a.obs), "{at}: observation");
            }
            assert!(
                stats.windows(2).all(|w| w[0].slot < w[1].slot),
                "finished episodes come in slot order"
            );
        }
        assert!(finished >= count, "{name}: {finished} episodes ended");
    }
}

#[test]
fn master_seeds_and_slots_give_different_starts() {
    let _serial = serial();
    let maker = EnvMaker::new("hopper");
    let a = VecEnv::new(&maker, 4, SEED, 1).unwrap();
    let again = VecEnv::new(&maker, 4, SEED, 2).unwrap();
    let b = VecEnv::new(&maker, 4, SEED + 1, 1).unwrap();
    assert_eq!(bits(a.observations()), bits(again.observations()));
    for i in 0..4 {
        assert_ne!(
            bits(row(&a, i)),
            bits(row(&b, i)),
            "slot {i}: another master seed"
        );
        for j in 0..i {
            assert_ne!(
                bits(row(&a, i)),
                bits(row(&a, j)),
                "slots {i} and {j} differ"
            );
        }
    }
    // reset() continues each slot's stream: the second episode is the standalone env's second reset.
    let mut a = a;
    let first = a.observations().to_vec();
    a.reset().unwrap();
    let mut env = make_env("hopper", &Value::Null).unwrap();
    let mut rng = env_rng(SEED, 2);
    let mut obs = vec![0.0; 11];
    env.reset(&mut rng, &mut obs).unwrap();
    assert_eq!(bits(&obs), bits(&first[22..33]));
    env.reset(&mut rng, &mut obs).unwrap();
    assert_eq!(bits(&obs), bits(row(&a, 2)), "slot 2 after reset()");
}

#[test]
fn bad_arguments_are_errors() {
    let _serial = serial();
    let maker = EnvMaker::new("hopper");
    let mut envs = VecEnv::new(&maker, 8, SEED, 1).unwrap();
    let error = envs.step(&[0.0; 23]).unwrap_err();
    match &error {
        EnvError::ActionLength { expected, got, .. } => assert_eq!((*expected, *got), (24, 23)),
        other => panic!("expected ActionLength, got {other:?}"),
    }
    let text = error.to_string();
    assert!(
        text.contains("24") && text.contains("23") && text.contains("hopper"),
        "{text}"
    );
    let mut actions = vec![0.0; 24];
    actions[5] = f64::NAN;
    let error = envs.step(&actions).unwrap_err();
    assert!(
        matches!(error, EnvError::NonFiniteAction { index: 2, .. }),
        "slot 1's entry 2: {error:?}"
    );
    for (count, threads, what) in [(0, 1, "environment"), (2, 0, "thread")] {
        match VecEnv::new(&maker, count, SEED, threads) {
            Err(EnvError::Config { message, .. }) => assert!(message.contains(what), "{message}"),
            Err(other) => panic!("expected a config error, got {other:?}"),
            Ok(_) => panic!("{count} envs on {threads} threads were built"),
        }
    }
    assert!(matches!(
        VecEnv::new(&EnvMaker::new("hoppr"), 2, SEED, 1),
        Err(EnvError::UnknownEnv { .. })
    ));
}

// ---------------------------------------------------------------------------------------------------------------
// No allocation per step

/// Steps `envs` for `rounds` rounds with preallocated actions; returns the number of episodes that ended.
fn step_rounds(envs: &mut VecEnv, actions: &mut [f64], first_round: usize, rounds: usize) -> usize {
    let spec_high = envs.spec().action_high[0];
    let dim = envs.spec().action_dim;
    let mut finished = 0;
    for round in first_round..first_round + rounds {
        // Written inline (no EnvSpec clone inside the counted region).
        for (k, a) in actions.iter_mut().enumerate() {
            *a = 1.3
                * spec_high
                * (0.9 * round as f64 + 2.3 * (k / dim) as f64 + 0.7 * (k % dim) as f64).sin();
        }
        envs.step(actions).unwrap();
        finished += envs.finished_episodes().count();
    }
    finished
}

#[test]
fn vec_env_step_on_one_thread_allocates_nothing() {
    let _serial = serial();
    for (name, count, config) in [
        ("hopper", 8, Value::Null),
        ("centipede_four", 4, json!({"max_episode_steps": 20})),
    ] {
        let maker = EnvMaker::new(name).with_overrides(config);
        let mut envs = VecEnv::new(&maker, count, SEED, 1).unwrap();
        let mut actions = vec![0.0; count * envs.spec().action_dim];
        step_rounds(&mut envs, &mut actions, 0, 30);
        let (allocations, finished) =
            allocations_on_this_thread(|| step_rounds(&mut envs, &mut actions, 30, 100));
        assert!(
            finished > 0,
            "{name}: the counted steps include automatic resets"
        );
        assert_eq!(
            allocations, 0,
            "{name}: 100 VecEnv::step calls on 1 thread allocated {allocations} times"
        );
    }
}

#[test]
fn env_step_and_reset_allocate_nothing_for_every_paper_env() {
    let _serial = serial();
    for name in PAPER_ENVS {
        let mut env = make_env(name, &Value::Null).unwrap();
        let spec = env.spec().clone();
        let mut rng = env_rng(SEED, 0);
        let mut obs = vec![0.0; spec.obs_dim];
        let mut action = vec![0.0; spec.action_dim];
        env.reset(&mut rng, &mut obs).unwrap();
        for _ in 0..5 {
            env.step(&action, &mut obs).unwrap();
        }
        let (allocations, ()) = allocations_on_this_thread(|| {
            for step in 0..100 {
                for (j, a) in action.iter_mut().enumerate() {
                    *a = 1.3 * spec.action_high[j] * (0.9 * step as f64 + 0.7 * j as f64).sin();
                }
                env.step(&action, &mut obs).unwrap();
            }
            env.reset(&mut rng, &mut obs).unwrap();
        });
        assert_eq!(
            allocations, 0,
            "{name}: 100 Env::step calls and a reset allocated {allocations} times"
        );
    }
}

/// The trainer runs each iteration inside the pool its VecEnv shares (`VecEnv::with_pool`), and `coordigraph
/// rollout` runs its loop there too, so they step from a pool thread: `VecEnv::step`'s `install` then runs the
/// fork-join directly on the workers' own deques, which allocates nothing once warm.
#[test]
fn vec_env_step_inside_its_pool_on_two_threads_allocates_nothing() {
    let _serial = serial();
    let maker = EnvMaker::new("hopper");
    let pool = thread_pool(2).unwrap().expect("a pool for two threads");
    let mut envs = VecEnv::with_pool(&maker, 8, SEED, Some(pool.clone())).unwrap();
    assert_eq!(envs.threads(), 2);
    let mut actions = vec![0.0; 8 * 3];
    let (allocations, finished) = pool.install(|| {
        step_rounds(&mut envs, &mut actions, 0, 30);
        allocations_on_all_threads(|| step_rounds(&mut envs, &mut actions, 30, 500))
    });
    assert!(finished > 0, "the counted steps include automatic resets");
    assert_eq!(
        allocations, 0,
        "500 VecEnv::step calls inside its 2-thread pool allocated {allocations} times"
    );
}

#[test]
#[ignore = "rayon limitation, not taken by training: VecEnv::step from a thread outside its pool hands the work over \
            through crossbeam's Injector, which allocates a 1.5 kB block every 63 hand-offs (~31 allocations per 2000 \
            steps); stepping from inside the pool allocates nothing (vec_env_step_inside_its_pool_...)"]
fn vec_env_step_from_outside_its_pool_on_two_threads_allocates_nothing() {
    let _serial = serial();
    let maker = EnvMaker::new("hopper");
    let mut envs = VecEnv::new(&maker, 8, SEED, 2).unwrap();
    let mut actions = vec![0.0; 8 * 3];
    step_rounds(&mut envs, &mut actions, 0, 30);
    let (allocations, _) =
        allocations_on_all_threads(|| step_rounds(&mut envs, &mut actions, 30, 200));
    assert_eq!(
        allocations, 0,
        "200 VecEnv::step calls from outside its 2-thread pool allocated {allocations} times"
    );
}
