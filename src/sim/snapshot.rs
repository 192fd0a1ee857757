//! Exact copies of a simulation state, for checkpoints that resume bit for bit.
//!
//! Restoring only `qpos`/`qvel` is not enough: the next step's constraint solver warm-starts from
//! `qacc_warmstart`, and the derived quantities an environment reads after `mj_step` (body positions, contact
//! forces) come from the step's last integrator stage, which `mj_forward` would not reproduce. So a snapshot keeps
//! MuJoCo's whole array buffer (every state and derived array of the `mjData`) plus the scalar fields that
//! describe it.

use serde::{Deserialize, Serialize};

use super::data::Data;
use super::error::{SimError, SimResult};

/// Everything needed to put an `mjData` of the same model back into an identical state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DataSnapshot {
    /// The contents of `mjData.buffer` (all arrays).
    pub buffer: Vec<u8>,
    pub time: f64,
    pub energy: [f64; 2],
    /// Active equality, friction, total constraint and contact counts.
    pub ne: i32,
    pub nf: i32,
    pub nefc: i32,
    pub ncon: i32,
    /// Warning counters (`lastinfo`, `number`) by kind.
    pub warnings: Vec<(i32, i32)>,
    pub solver_iter: i32,
    pub solver_nnz: i32,
    pub solver_fwdinv: [f64; 2],
}

impl Data {
    /// Copies the complete state.
    pub fn snapshot(&self) -> DataSnapshot {
        let raw = self.raw();
        let len = raw.nbuffer as usize;
        // SAFETY: mj_makeData allocated `buffer` with `nbuffer` bytes, alive as long as `self`; we only read it.
        let buffer = unsafe { std::slice::from_raw_parts(raw.buffer as *const u8, len) }.to_vec();
        DataSnapshot {
            buffer,
            time: raw.time,
            energy: raw.energy,
            ne: raw.ne,
            nf: raw.nf,
            nefc: raw.nefc,
            ncon: raw.ncon,
            warnings: raw.warning.iter().map(|w| (w.lastinfo, w.number)).collect(),
            solver_iter: raw.solver_iter,
            solver_nnz: raw.solver_nnz,
            solver_fwdinv: raw.solver_fwdinv,
        }
    }

    /// Puts back a state taken from data of the same model.
    pub fn restore(&mut self, snapshot: &DataSnapshot) -> SimResult<()> {
        let expected = self.raw().nbuffer as usize;
        if snapshot.buffer.len() != expected || snapshot.warnings.len() != self.raw().warning.len()
        {
            return Err(SimError::Shape {
                what: "data snapshot buffer",
                expected,
                got: snapshot.buffer.len(),
            });
        }
        let raw = self.raw_mut();
        // SAFETY: `buffer` holds exactly `nbuffer` bytes (checked above) and `&mut self` makes the write exclusive;
        // the buffer holds plain numbers and indices, no pointers, so copying bytes between datas of one model is
        // what mj_copyData does too.
        unsafe {
            std::ptr::copy_nonoverlapping(
                snapshot.buffer.as_ptr(),
                raw.buffer as *mut u8,
                expected,
            );
        }
        raw.time = snapshot.time;
        raw.energy = snapshot.energy;
        raw.ne = snapshot.ne;
        raw.nf = snapshot.nf;
        raw.nefc = snapshot.nefc;
        raw.ncon = snapshot.ncon;
        for (w, &(lastinfo, number)) in raw.warning.iter_mut().zip(&snapshot.warnings) {
            w.lastinfo = lastinfo;
            w.number = number;
        }
        raw.solver_iter = snapshot.solver_iter;
        raw.solver_nnz = snapshot.solver_nnz;
        raw.solver_fwdinv = snapshot.solver_fwdinv;
        Ok(())
    }
}
