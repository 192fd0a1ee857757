//! MuJoCo's global error and warning hooks.
//!
//! MuJoCo's default error handler calls `exit()` silently and its warning handler writes `MUJOCO_LOG.TXT` into the
//! working directory. We install handlers once, before the first model is loaded: a fatal error is printed and the
//! process aborts (MuJoCo's contract: the handler must not return, and unwinding through C is not allowed); a
//! warning is counted and its text kept per thread, and the per-data counters (`mjData.warning`) tell the caller.
//! The safe layer checks sizes before every call so that fatal errors are not reachable through it.

use std::cell::RefCell;
use std::ffi::{c_char, CStr};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Once;

static INSTALL: Once = Once::new();
static WARNINGS_SEEN: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static LAST_WARNING: RefCell<Option<String>> = const { RefCell::new(None) };
}

fn message(text: *const c_char) -> String {
    if text.is_null() {
        return String::from("(no message)");
    }
    // SAFETY: MuJoCo passes a NUL-terminated string that lives for the duration of the call.
    unsafe { CStr::from_ptr(text) }
        .to_string_lossy()
        .into_owned()
}

unsafe extern "C" fn on_error(text: *const c_char) {
    eprintln!(
        "coordigraph: MuJoCo fatal error: {}. MuJoCo cannot continue after an error; aborting.",
        message(text)
    );
    std::process::abort();
}

unsafe extern "C" fn on_warning(text: *const c_char) {
    WARNINGS_SEEN.fetch_add(1, Ordering::Relaxed);
    let text = message(text);
    LAST_WARNING.with(|last| *last.borrow_mut() = Some(text));
}

/// Installs the handlers (idempotent, thread-safe).
pub(crate) fn install() {
    INSTALL.call_once(|| {
        // SAFETY: these globals are written exactly once, inside `call_once`, before any model is loaded by this
        // crate; MuJoCo only reads them when it reports an error or warning.
        unsafe {
            mujoco_sys::mju_user_error = Some(on_error);
            mujoco_sys::mju_user_warning = Some(on_warning);
        }
    });
}

/// Number of warnings MuJoCo has reported through its handler in this process (all threads).
pub fn warnings_reported() -> u64 {
    WARNINGS_SEEN.load(Ordering::Relaxed)
}

/// Takes the text of the last MuJoCo warning raised on this thread, if any.
pub fn take_last_warning() -> Option<String> {
    LAST_WARNING.with(|last| last.borrow_mut().take())
}
