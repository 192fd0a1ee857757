//! A headless OpenGL context from Mesa's OSMesa (software rendering on llvmpipe), loaded at run time.
//!
//! libmujoco links no GL library: `mjr_makeContext` loads OpenGL's entry points through the `*GetProcAddress` of
//! whichever platform library the process has loaded (EGL, OSMesa or GLX), from the context that is current on the
//! calling thread. So rendering only needs a current context, and making one needs no display and no GPU.
//!
//! `libOSMesa.so.8` (Debian's `libosmesa6`) is opened with `dlopen` the first time a context is made, never linked:
//! the binary starts, trains and evaluates on machines without Mesa, and only `coordigraph render` needs it. It
//! is opened with `RTLD_GLOBAL` so that MuJoCo's loader finds `OSMesaGetProcAddress` in the process, and it is
//! never unloaded: MuJoCo keeps the GL function pointers it resolved for the life of the process.

use std::ffi::{c_int, c_uint, c_void};
use std::marker::PhantomData;
use std::ptr::NonNull;
use std::sync::OnceLock;

use libloading::os::unix::{Library, RTLD_GLOBAL, RTLD_NOW};

use super::error::RenderError;

/// Sonames tried in order: Debian 12's library, then the names older and other distributions use.
const LIBRARY_NAMES: [&str; 3] = ["libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"];
/// What to install when no OSMesa library loads.
pub(crate) const INSTALL_HINT: &str = "rendering needs Mesa's off-screen OpenGL: install it with \
                                       `apt-get install libosmesa6` (scripts/install-deps.sh does)";

const GL_RGBA: c_uint = 0x1908;
const GL_UNSIGNED_BYTE: c_uint = 0x1401;

type CreateContextExt = unsafe extern "C" fn(
    format: c_uint,
    depth_bits: c_int,
    stencil_bits: c_int,
    accum_bits: c_int,
    sharelist: *mut c_void,
) -> *mut c_void;
type MakeCurrent = unsafe extern "C" fn(
    context: *mut c_void,
    buffer: *mut c_void,
    kind: c_uint,
    width: c_int,
    height: c_int,
) -> u8;
type DestroyContext = unsafe extern "C" fn(context: *mut c_void);

/// The three OSMesa entry points we call, resolved once per process.
struct OsMesa {
    create_context_ext: CreateContextExt,
    make_current: MakeCurrent,
    destroy_context: DestroyContext,
}

fn load() -> Result<OsMesa, String> {
    let mut failures = Vec::new();
    for name in LIBRARY_NAMES {
        // SAFETY: libOSMesa's initialisers only set up Mesa's own state; loading it has no other side effect.
        let library = match unsafe { Library::open(Some(name), RTLD_NOW | RTLD_GLOBAL) } {
            Ok(library) => library,
            Err(error) => {
                failures.push(error.to_string());
                continue;
            }
        };
        // SAFETY: see `resolve`; the library is never unloaded (leaked below once resolved), so the function
        // pointers stay valid for the life of the process.
        let resolved = unsafe { resolve(&library) };
        match resolved {
            Ok(functions) => {
                std::mem::forget(library);
                return Ok(functions);
            }
            Err(error) => failures.push(format!("{name}: {error}")),
        }
    }
    // The first name is the one a Debian 12 system would have: its failure is the one worth showing.
    Err(failures.swap_remove(0))
}

/// # Safety
/// `library` must be an OSMesa library: the types above are the prototypes of <GL/osmesa.h> (GLenum = unsigned
/// int, GLint and GLsizei = int, GLboolean = unsigned char, OSMesaContext = pointer), and the pointers returned are
/// valid only while the library stays loaded.
unsafe fn resolve(library: &Library) -> Result<OsMesa, libloading::Error> {
    // SAFETY: guaranteed by the caller; each symbol is read with its prototype's type.
    unsafe {
        Ok(OsMesa {
            create_context_ext: *library.get::<CreateContextExt>(b"OSMesaCreateContextExt\0")?,
            make_current: *library.get::<MakeCurrent>(b"OSMesaMakeCurrent\0")?,
            destroy_context: *library.get::<DestroyContext>(b"OSMesaDestroyContext\0")?,
        })
    }
}

fn osmesa() -> Result<&'static OsMesa, RenderError> {
    static OSMESA: OnceLock<Result<OsMesa, String>> = OnceLock::new();
    OSMESA
        .get_or_init(load)
        .as_ref()
        .map_err(|reason| RenderError::NoOpenGl {
            reason: reason.clone(),
            hint: INSTALL_HINT,
        })
}

/// An OSMesa context with a small colour buffer of its own; MuJoCo renders into its own offscreen framebuffer.
/// Bound to the thread that made it (not `Send`): make it current before every GL call.
pub(crate) struct GlContext {
    functions: &'static OsMesa,
    context: NonNull<c_void>,
    /// The default framebuffer OSMesa draws into: RGBA, `width × height`. Alive as long as the context.
    buffer: Vec<u8>,
    width: c_int,
    height: c_int,
    _not_send: PhantomData<*const ()>,
}

impl GlContext {
    /// Makes a compatibility-profile context with a 24-bit depth and 8-bit stencil buffer, current on this thread.
    pub(crate) fn new(width: u32, height: u32) -> Result<GlContext, RenderError> {
        let functions = osmesa()?;
        // SAFETY: OSMESA_RGBA with 24 depth, 8 stencil and no accumulation bits are valid arguments; a null
        // sharelist shares nothing. A null result means failure and is handled.
        let raw =
            unsafe { (functions.create_context_ext)(GL_RGBA, 24, 8, 0, std::ptr::null_mut()) };
        let context = NonNull::new(raw).ok_or_else(|| RenderError::Context {
            message: "OSMesaCreateContextExt returned no context".into(),
        })?;
        let (w, h) = (width.max(1), height.max(1));
        let mut gl = GlContext {
            functions,
            context,
            buffer: vec![0; w as usize * h as usize * 4],
            width: w as c_int,
            height: h as c_int,
            _not_send: PhantomData,
        };
        gl.make_current()?;
        Ok(gl)
    }

    /// Makes this context current on the calling thread (the thread that made it).
    pub(crate) fn make_current(&mut self) -> Result<(), RenderError> {
        // SAFETY: the context is live; the buffer holds width × height RGBA bytes of GL_UNSIGNED_BYTE and lives as
        // long as the context (it is freed after the context in `drop`).
        let ok = unsafe {
            (self.functions.make_current)(
                self.context.as_ptr(),
                self.buffer.as_mut_ptr() as *mut c_void,
                GL_UNSIGNED_BYTE,
                self.width,
                self.height,
            )
        };
        if ok == 0 {
            return Err(RenderError::Context {
                message: "OSMesaMakeCurrent failed".into(),
            });
        }
        Ok(())
    }
}

impl Drop for GlContext {
    fn drop(&mut self) {
        // SAFETY: the context was made by OSMesaCreateContextExt and is destroyed exactly once, before its buffer.
        unsafe { (self.functions.destroy_context)(self.context.as_ptr()) }
    }
}
