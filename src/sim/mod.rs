//! The safe MuJoCo layer: the only place in the crate with `unsafe`.
//!
//! [`Model`] owns a compiled `mjModel` and is shared read-only (`Arc<Model>`); [`Data`] owns one `mjData` per
//! worker and keeps its model alive. [`Renderer`] draws states offscreen into RGB frames, through an OpenGL
//! context it makes itself (OSMesa, loaded at run time: nothing else in the crate needs GL). Every call checks
//! sizes in Rust first, so MuJoCo's fatal-error path is not reachable from safe code; if it is reached anyway the
//! process prints MuJoCo's message before aborting.

mod bench;
mod data;
mod error;
mod gl;
mod handlers;
mod model;
mod render;
mod snapshot;

pub use bench::time_raw_steps;
pub use data::{Data, Warnings};
pub use error::{RenderError, RenderResult, SimError, SimResult};
pub use handlers::{take_last_warning, warnings_reported};
pub use model::{GeomType, JointType, Model, ModelSizes, ObjectKind};
pub use render::{CameraView, RenderSettings, Renderer, MAX_FRAME_SIDE};
pub use snapshot::DataSnapshot;

use std::ffi::CStr;
use std::sync::OnceLock;

/// `mjVERSION_HEADER` of the headers the bindings were generated from (222 for 2.2.2).
pub const HEADER_VERSION: i32 = mujoco_sys::HEADER_VERSION;

/// Version of the MuJoCo library loaded at run time (`mj_version()`, 222 for 2.2.2).
pub fn library_version() -> i32 {
    // SAFETY: mj_version has no preconditions.
    unsafe { mujoco_sys::mj_version() }
}

/// Version string of the loaded library, e.g. "2.2.2".
pub fn library_version_string() -> String {
    // SAFETY: mj_versionString returns a pointer to a static NUL-terminated string.
    unsafe { CStr::from_ptr(mujoco_sys::mj_versionString()) }
        .to_string_lossy()
        .into_owned()
}

/// Fails when the library on the loader path is not the version the bindings were built against.
pub fn check_library_version() -> SimResult<()> {
    static CHECKED: OnceLock<i32> = OnceLock::new();
    let library = *CHECKED.get_or_init(library_version);
    if library == HEADER_VERSION {
        Ok(())
    } else {
        Err(SimError::Version {
            library,
            header: HEADER_VERSION,
        })
    }
}
