//! The raw simulator loop, timed through the sys crate with nothing around it: the baseline that environment
//! benchmarks divide by.

use std::time::{Duration, Instant};

use mujoco_sys as sys;
use rand::{Rng, SeedableRng};

use super::error::{SimError, SimResult};
use super::model::Model;

/// Times `steps` calls of `mj_step` on a fresh `mjData` of `model`. Controls are redrawn uniformly inside the
/// control range every `control_period` steps, and the state returns to (`qpos`, `qvel`) every `reset_every`
/// steps, so that the loop visits states like an environment driven by a random policy does.
pub fn time_raw_steps(
    model: &Model,
    (qpos, qvel): (&[f64], &[f64]),
    steps: usize,
    control_period: usize,
    reset_every: usize,
    seed: u64,
) -> SimResult<Duration> {
    for (what, expected, got) in [
        ("qpos", model.nq(), qpos.len()),
        ("qvel", model.nv(), qvel.len()),
    ] {
        if expected != got {
            return Err(SimError::Shape {
                what,
                expected,
                got,
            });
        }
    }
    let m = model.as_ptr();
    let nu = model.nu();
    let range = model.actuator_ctrlrange().to_vec();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    // SAFETY: `m` is a valid model; mj_makeData returns null only when allocation fails (checked below).
    let d = unsafe { sys::mj_makeData(m) };
    if d.is_null() {
        return Err(SimError::Alloc("mjData"));
    }
    let (control_period, reset_every) = (control_period.max(1), reset_every.max(1));
    let start = Instant::now();
    for i in 0..steps {
        if i % reset_every == 0 {
            // SAFETY: `d` was made from `m` and is live until mj_deleteData below; qpos and qvel have nq and nv
            // entries (checked above), as mj_makeData allocated them.
            unsafe {
                sys::mj_resetData(m, d);
                std::ptr::copy_nonoverlapping(qpos.as_ptr(), (*d).qpos, qpos.len());
                std::ptr::copy_nonoverlapping(qvel.as_ptr(), (*d).qvel, qvel.len());
            }
        }
        if i % control_period == 0 && nu > 0 {
            // SAFETY: mj_makeData allocated `ctrl` with `nu` entries; nothing else aliases it during this borrow.
            let ctrl = unsafe { std::slice::from_raw_parts_mut((*d).ctrl, nu) };
            for (a, c) in ctrl.iter_mut().enumerate() {
                *c = rng.random_range(range[2 * a]..=range[2 * a + 1]);
            }
        }
        // SAFETY: `d` was made from `m`; both are live.
        unsafe { sys::mj_step(m, d) };
    }
    let elapsed = start.elapsed();
    // SAFETY: `d` came from mj_makeData and is freed once.
    unsafe { sys::mj_deleteData(d) };
    Ok(elapsed)
}
