//! Simulation state (`mjData`): owned by one worker, tied to the shared model it was made from.

use std::ptr::NonNull;
use std::sync::Arc;

use mujoco_sys as sys;

use super::error::{SimError, SimResult};
use super::model::Model;

/// Counts of the simulator's warnings since the last reset, by kind (`mjData.warning[*].number`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Warnings {
    /// Inertia matrix too close to singular.
    pub inertia: u32,
    /// Contact or constraint buffers full.
    pub buffer_full: u32,
    /// Bad (non-finite or huge) qpos, qvel or control: the state was reset by MuJoCo.
    pub bad_state: u32,
    /// Acceleration became non-finite: simulation unstable, MuJoCo reset the state.
    pub unstable: u32,
}

impl Warnings {
    pub fn total(&self) -> u32 {
        self.inertia + self.buffer_full + self.bad_state + self.unstable
    }
}

/// Owns one `mjData`, freed on drop, and keeps its model alive. `Send` (move it into a worker), not `Sync`.
pub struct Data {
    raw: NonNull<sys::mjData>,
    model: Arc<Model>,
}

// SAFETY: an mjData is only touched through `&mut self` or `&self` of its owner; moving it between threads is fine.
unsafe impl Send for Data {}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: `raw` came from mj_makeData, is owned by this value alone and is freed exactly once here.
        unsafe { sys::mj_deleteData(self.raw.as_ptr()) }
    }
}

/// Read-only slice accessor over an mjData array whose length is `model.count * width`.
macro_rules! data_slice {
    ($(#[$doc:meta])* $name:ident, $count:ident * $width:expr) => {
        $(#[$doc])*
        pub fn $name(&self) -> &[f64] {
            let len = self.model.raw().$count as usize * $width;
            // SAFETY: mj_makeData allocated this array with `count * width` mjtNum for the data's lifetime.
            unsafe { slice_or_empty(self.raw().$name, len) }
        }
    };
}

/// Mutable slice accessor, as `data_slice`.
macro_rules! data_slice_mut {
    ($(#[$doc:meta])* $name:ident => $field:ident, $count:ident * $width:expr) => {
        $(#[$doc])*
        pub fn $name(&mut self) -> &mut [f64] {
            let len = self.model.raw().$count as usize * $width;
            // SAFETY: as for the read accessor; `&mut self` makes the borrow exclusive.
            unsafe { slice_or_empty_mut(self.raw_mut().$field, len) }
        }
    };
}

/// # Safety
/// `ptr` must be valid for `len` reads for the returned lifetime (it may be dangling when `len == 0`).
unsafe fn slice_or_empty<'a>(ptr: *const f64, len: usize) -> &'a [f64] {
    if len == 0 {
        &[]
    } else {
        // SAFETY: guaranteed by the caller.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }
}

/// # Safety
/// `ptr` must be valid for `len` exclusive writes for the returned lifetime (or `len == 0`).
unsafe fn slice_or_empty_mut<'a>(ptr: *mut f64, len: usize) -> &'a mut [f64] {
    if len == 0 {
        &mut []
    } else {
        // SAFETY: guaranteed by the caller.
        unsafe { std::slice::from_raw_parts_mut(ptr, len) }
    }
}

impl Data {
    /// Allocates state for `model`, at its reference configuration (`mj_resetData` semantics).
    pub fn new(model: Arc<Model>) -> SimResult<Data> {
        // SAFETY: the model pointer is valid; mj_makeData returns null only when allocation fails.
        let raw = unsafe { sys::mj_makeData(model.as_ptr()) };
        let raw = NonNull::new(raw).ok_or(SimError::Alloc("mjData"))?;
        Ok(Data { raw, model })
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub(super) fn raw(&self) -> &sys::mjData {
        // SAFETY: `raw` is a valid mjData for as long as `self` lives.
        unsafe { self.raw.as_ref() }
    }

    pub(super) fn raw_mut(&mut self) -> &mut sys::mjData {
        // SAFETY: as above, and `&mut self` makes the access exclusive.
        unsafe { self.raw.as_mut() }
    }

    /// Makes this state an exact copy of `other`, a state of the same model (`mj_copyData`): every state and
    /// derived array, allocating nothing.
    pub fn copy_from(&mut self, other: &Data) -> SimResult<()> {
        if !Arc::ptr_eq(&self.model, &other.model) {
            return Err(SimError::DifferentModels {
                what: "copying simulation state",
            });
        }
        // SAFETY: both datas were made from this model (checked above), so their buffers have the same layout;
        // `&mut self` and `&other` are distinct objects (a `&mut` and a `&` cannot alias).
        unsafe { sys::mj_copyData(self.raw.as_ptr(), self.model.as_ptr(), other.raw.as_ptr()) };
        Ok(())
    }

    pub(super) fn as_mut_ptr(&mut self) -> *mut sys::mjData {
        self.raw.as_ptr()
    }

    /// Advances the simulation by one timestep (`mj_step`).
    pub fn step(&mut self) {
        // SAFETY: model and data are valid and match (the data was made from this model).
        unsafe { sys::mj_step(self.model.as_ptr(), self.raw.as_ptr()) }
    }

    /// Recomputes derived quantities (positions, velocities, forces) from the state without integrating.
    pub fn forward(&mut self) {
        // SAFETY: as for `step`.
        unsafe { sys::mj_forward(self.model.as_ptr(), self.raw.as_ptr()) }
    }

    /// Fills `cfrc_ext`, `cacc` and `cfrc_int`, which `mj_step` leaves stale (MuJoCo >= 2.0).
    pub fn rne_post_constraint(&mut self) {
        // SAFETY: as for `step`.
        unsafe { sys::mj_rnePostConstraint(self.model.as_ptr(), self.raw.as_ptr()) }
    }

    /// Resets to the model's reference configuration and clears warnings (`mj_resetData`).
    pub fn reset(&mut self) {
        // SAFETY: as for `step`.
        unsafe { sys::mj_resetData(self.model.as_ptr(), self.raw.as_ptr()) }
    }

    /// Sets position and velocity, then runs `forward` so that derived quantities match.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> SimResult<()> {
        check_len("qpos", self.model.nq(), qpos.len())?;
        check_len("qvel", self.model.nv(), qvel.len())?;
        self.qpos_mut().copy_from_slice(qpos);
        self.qvel_mut().copy_from_slice(qvel);
        self.forward();
        Ok(())
    }

    /// Sets the controls (length `nu`).
    pub fn set_ctrl(&mut self, ctrl: &[f64]) -> SimResult<()> {
        check_len("ctrl", self.model.nu(), ctrl.len())?;
        self.ctrl_mut().copy_from_slice(ctrl);
        Ok(())
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.raw().time
    }

    /// Warning counters since the last reset or [`Data::take_warnings`], read without clearing them.
    ///
    /// MuJoCo's auto-reset (after a bad state or acceleration) clears every counter and then sets the one that
    /// caused it to 1, so across two instabilities these counters read 1, not 2: to count every warning, use
    /// [`Data::take_warnings`] after each step.
    pub fn warnings(&self) -> Warnings {
        let w = &self.raw().warning;
        let n = |k: u32| w[k as usize].number as u32;
        Warnings {
            inertia: n(sys::mjtWarning__mjWARN_INERTIA),
            buffer_full: n(sys::mjtWarning__mjWARN_CONTACTFULL)
                + n(sys::mjtWarning__mjWARN_CNSTRFULL)
                + n(sys::mjtWarning__mjWARN_VGEOMFULL),
            bad_state: n(sys::mjtWarning__mjWARN_BADQPOS)
                + n(sys::mjtWarning__mjWARN_BADQVEL)
                + n(sys::mjtWarning__mjWARN_BADCTRL),
            unstable: n(sys::mjtWarning__mjWARN_BADQACC),
        }
    }

    /// Returns the warning counters (as [`Data::warnings`]) and zeroes them, so that the next call counts only the
    /// warnings raised after this one. `lastinfo` (the index MuJoCo reported) is kept.
    pub fn take_warnings(&mut self) -> Warnings {
        let taken = self.warnings();
        for w in self.raw_mut().warning.iter_mut() {
            w.number = 0;
        }
        taken
    }

    data_slice!(
        /// Generalised positions (nq).
        qpos, nq * 1);
    data_slice!(
        /// Generalised velocities (nv).
        qvel, nv * 1);
    data_slice!(
        /// Actuator controls (nu).
        ctrl, nu * 1);
    data_slice!(
        /// Body frame positions in the world (nbody × 3).
        xpos, nbody * 3);
    data_slice!(
        /// Body orientations as quaternions w, x, y, z (nbody × 4).
        xquat, nbody * 4);
    data_slice!(
        /// Body orientations as row-major rotation matrices (nbody × 9).
        xmat, nbody * 9);
    data_slice!(
        /// Body centres of mass in the world (nbody × 3).
        xipos, nbody * 3);
    data_slice!(
        /// Centre of mass of each body's subtree (nbody × 3).
        subtree_com, nbody * 3);
    data_slice!(
        /// Joint anchors in the world (njnt × 3).
        xanchor, njnt * 3);
    data_slice!(
        /// Joint axes in the world (njnt × 3).
        xaxis, njnt * 3);
    data_slice!(
        /// Geom positions in the world (ngeom × 3).
        geom_xpos, ngeom * 3);
    data_slice!(
        /// Body velocities in the centre-of-mass frame, rotation first (nbody × 6).
        cvel, nbody * 6);
    data_slice!(
        /// Body inertias in the centre-of-mass frame (nbody × 10).
        cinert, nbody * 10);
    data_slice!(
        /// External (contact) forces on each body, torque first (nbody × 6); needs `rne_post_constraint`.
        cfrc_ext, nbody * 6);
    data_slice!(
        /// Actuator forces in joint space (nv).
        qfrc_actuator, nv * 1);

    data_slice_mut!(qpos_mut => qpos, nq * 1);
    data_slice_mut!(qvel_mut => qvel, nv * 1);
    data_slice_mut!(ctrl_mut => ctrl, nu * 1);
}

fn check_len(what: &'static str, expected: usize, got: usize) -> SimResult<()> {
    if expected == got {
        Ok(())
    } else {
        Err(SimError::Shape {
            what,
            expected,
            got,
        })
    }
}
