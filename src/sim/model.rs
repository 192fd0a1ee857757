//! A compiled MuJoCo model (`mjModel`), immutable once loaded and shared between workers.

use std::ffi::{c_char, CStr, CString};
use std::path::Path;
use std::ptr::NonNull;
use std::sync::Mutex;

use mujoco_sys as sys;

use super::error::{SimError, SimResult};
use super::{check_library_version, handlers};

/// MuJoCo's XML parser keeps global state: one load at a time.
static LOADER: Mutex<()> = Mutex::new(());
const ERROR_BUFFER: usize = 1000;
const VFS_NAME: &str = "model.xml";

/// The kind of a joint, from `mjtJoint`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    Free,
    Ball,
    Slide,
    Hinge,
}

impl JointType {
    fn from_raw(raw: i32) -> Self {
        match raw as u32 {
            sys::mjtJoint__mjJNT_FREE => JointType::Free,
            sys::mjtJoint__mjJNT_BALL => JointType::Ball,
            sys::mjtJoint__mjJNT_SLIDE => JointType::Slide,
            _ => JointType::Hinge,
        }
    }

    /// Entries of `qpos` this joint uses.
    pub fn qpos_len(self) -> usize {
        match self {
            JointType::Free => 7,
            JointType::Ball => 4,
            JointType::Slide | JointType::Hinge => 1,
        }
    }

    /// Degrees of freedom (entries of `qvel`).
    pub fn dof_len(self) -> usize {
        match self {
            JointType::Free => 6,
            JointType::Ball => 3,
            JointType::Slide | JointType::Hinge => 1,
        }
    }
}

/// The primitive shape of a geom, from `mjtGeom`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeomType {
    Plane,
    HeightField,
    Sphere,
    Capsule,
    Ellipsoid,
    Cylinder,
    Box,
    Mesh,
}

impl GeomType {
    fn from_raw(raw: i32) -> Self {
        match raw as u32 {
            sys::mjtGeom__mjGEOM_PLANE => GeomType::Plane,
            sys::mjtGeom__mjGEOM_HFIELD => GeomType::HeightField,
            sys::mjtGeom__mjGEOM_SPHERE => GeomType::Sphere,
            sys::mjtGeom__mjGEOM_CAPSULE => GeomType::Capsule,
            sys::mjtGeom__mjGEOM_ELLIPSOID => GeomType::Ellipsoid,
            sys::mjtGeom__mjGEOM_CYLINDER => GeomType::Cylinder,
            sys::mjtGeom__mjGEOM_BOX => GeomType::Box,
            _ => GeomType::Mesh,
        }
    }
}

/// Object kinds that carry names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectKind {
    Body,
    Joint,
    Geom,
    Actuator,
    Camera,
}

impl ObjectKind {
    fn raw(self) -> i32 {
        (match self {
            ObjectKind::Body => sys::mjtObj__mjOBJ_BODY,
            ObjectKind::Joint => sys::mjtObj__mjOBJ_JOINT,
            ObjectKind::Geom => sys::mjtObj__mjOBJ_GEOM,
            ObjectKind::Actuator => sys::mjtObj__mjOBJ_ACTUATOR,
            ObjectKind::Camera => sys::mjtObj__mjOBJ_CAMERA,
        }) as i32
    }

    fn label(self) -> &'static str {
        match self {
            ObjectKind::Body => "body",
            ObjectKind::Joint => "joint",
            ObjectKind::Geom => "geom",
            ObjectKind::Actuator => "actuator",
            ObjectKind::Camera => "camera",
        }
    }
}

/// The sizes that identify a model's structure; two models that reproduce each other have equal sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelSizes {
    pub nq: usize,
    pub nv: usize,
    pub nu: usize,
    pub nbody: usize,
    pub njnt: usize,
    pub ngeom: usize,
}

/// Owns one `mjModel`, freed on drop. Immutable after loading, so it is shared between threads (`Arc<Model>`).
pub struct Model {
    raw: NonNull<sys::mjModel>,
}

// SAFETY: MuJoCo never mutates an mjModel during simulation; we expose no mutation, so shared reads are sound.
unsafe impl Send for Model {}
// SAFETY: as above, concurrent `mj_step` calls on different mjData with one mjModel are supported by MuJoCo.
unsafe impl Sync for Model {}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: `raw` came from mj_loadXML, is owned by this value alone and is freed exactly once here.
        unsafe { sys::mj_deleteModel(self.raw.as_ptr()) }
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("sizes", &self.sizes())
            .finish()
    }
}

fn error_text(buffer: &[c_char]) -> String {
    // SAFETY: the buffer is zero-initialised and MuJoCo writes a NUL-terminated string shorter than its size.
    let text = unsafe { CStr::from_ptr(buffer.as_ptr()) }
        .to_string_lossy()
        .trim()
        .to_string();
    if text.is_empty() {
        "unknown error (MuJoCo returned no model and no message)".into()
    } else {
        text
    }
}

/// Owns a heap-allocated `mjVFS` (about 2 MB: too large for the stack).
struct Vfs(NonNull<sys::mjVFS>);

impl Vfs {
    fn with_file(name: &str, contents: &[u8]) -> SimResult<Vfs> {
        let layout = std::alloc::Layout::new::<sys::mjVFS>();
        // SAFETY: the layout is that of mjVFS and non-zero-sized; zeroed memory is a valid mjVFS before
        // mj_defaultVFS initialises it.
        let ptr = unsafe { std::alloc::alloc_zeroed(layout) } as *mut sys::mjVFS;
        let vfs = Vfs(NonNull::new(ptr).ok_or(SimError::Alloc("a virtual file system"))?);
        let cname = CString::new(name).expect("VFS name has no NUL");
        // SAFETY: `vfs.0` points to an mjVFS we own; mj_makeEmptyFileVFS allocates `contents.len()` bytes for the
        // new file, into which we copy exactly that many bytes.
        unsafe {
            sys::mj_defaultVFS(vfs.0.as_ptr());
            let size = i32::try_from(contents.len().max(1))
                .map_err(|_| SimError::Alloc("an XML string over 2 GB"))?;
            if sys::mj_makeEmptyFileVFS(vfs.0.as_ptr(), cname.as_ptr(), size) != 0 {
                return Err(SimError::Alloc("a file in the virtual file system"));
            }
            let index = sys::mj_findFileVFS(vfs.0.as_ptr(), cname.as_ptr());
            let data = (*vfs.0.as_ptr()).filedata[index as usize] as *mut u8;
            std::ptr::copy_nonoverlapping(contents.as_ptr(), data, contents.len());
        }
        Ok(vfs)
    }
}

impl Drop for Vfs {
    fn drop(&mut self) {
        // SAFETY: frees the files mj_makeEmptyFileVFS allocated, then the struct we allocated with this layout.
        unsafe {
            sys::mj_deleteVFS(self.0.as_ptr());
            std::alloc::dealloc(
                self.0.as_ptr() as *mut u8,
                std::alloc::Layout::new::<sys::mjVFS>(),
            );
        }
    }
}

/// Generates a read-only slice accessor over an mjModel array of `count * width` elements.
macro_rules! model_slice {
    ($(#[$doc:meta])* $name:ident: $ty:ty, $count:ident * $width:expr) => {
        $(#[$doc])*
        pub fn $name(&self) -> &[$ty] {
            let m = self.raw();
            let len = m.$count as usize * $width;
            if len == 0 {
                return &[];
            }
            // SAFETY: MuJoCo allocates this array with `count * width` elements for the model's lifetime.
            unsafe { std::slice::from_raw_parts(m.$name as *const $ty, len) }
        }
    };
}

impl Model {
    fn load(origin: String, file: &CStr, vfs: Option<&Vfs>) -> SimResult<Model> {
        check_library_version()?;
        handlers::install();
        let mut error = vec![0 as c_char; ERROR_BUFFER];
        let _guard = LOADER
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let vfs_ptr = vfs.map_or(std::ptr::null(), |v| v.0.as_ptr() as *const sys::mjVFS);
        // SAFETY: `file` is NUL-terminated, `vfs_ptr` is null or a live mjVFS, and `error` has ERROR_BUFFER bytes.
        let raw = unsafe {
            sys::mj_loadXML(
                file.as_ptr(),
                vfs_ptr,
                error.as_mut_ptr(),
                ERROR_BUFFER as i32,
            )
        };
        match NonNull::new(raw) {
            Some(raw) => Ok(Model { raw }),
            None => Err(SimError::Load {
                origin,
                message: error_text(&error),
            }),
        }
    }

    /// Loads and compiles an MJCF file.
    pub fn from_xml_path(path: impl AsRef<Path>) -> SimResult<Model> {
        let path = path.as_ref();
        std::fs::metadata(path).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let file =
            CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| SimError::Load {
                origin: path.display().to_string(),
                message: "path contains a NUL byte".into(),
            })?;
        Model::load(path.display().to_string(), &file, None)
    }

    /// Loads and compiles MJCF text (it may not include other files).
    pub fn from_xml_str(xml: &str) -> SimResult<Model> {
        let vfs = Vfs::with_file(VFS_NAME, xml.as_bytes())?;
        let file = CString::new(VFS_NAME).expect("VFS name has no NUL");
        Model::load("the MJCF string".into(), &file, Some(&vfs))
    }

    /// The raw struct, for the data layer and scalar fields.
    pub(crate) fn raw(&self) -> &sys::mjModel {
        // SAFETY: `raw` is a valid mjModel for as long as `self` lives and is never mutated.
        unsafe { self.raw.as_ref() }
    }

    pub(crate) fn as_ptr(&self) -> *const sys::mjModel {
        self.raw.as_ptr()
    }

    pub fn nq(&self) -> usize {
        self.raw().nq as usize
    }
    pub fn nv(&self) -> usize {
        self.raw().nv as usize
    }
    pub fn nu(&self) -> usize {
        self.raw().nu as usize
    }
    pub fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    pub fn njnt(&self) -> usize {
        self.raw().njnt as usize
    }
    pub fn ngeom(&self) -> usize {
        self.raw().ngeom as usize
    }
    /// Cameras defined in the model (`<camera>` elements).
    pub fn ncam(&self) -> usize {
        self.raw().ncam as usize
    }

    /// Spatial extent of the model in its reference configuration (`stat.extent`), the scale of its scene.
    pub fn extent(&self) -> f64 {
        self.raw().stat.extent
    }

    /// An independent copy of the model (`mj_copyModel`), changed by `edit` before anything else sees it.
    pub(super) fn copy_with(&self, edit: impl FnOnce(&mut sys::mjModel)) -> SimResult<Model> {
        // SAFETY: a null destination makes mj_copyModel allocate a new model, which it fills from the valid source;
        // a null result means the allocation failed.
        let raw = unsafe { sys::mj_copyModel(std::ptr::null_mut(), self.as_ptr()) };
        let mut raw = NonNull::new(raw).ok_or(SimError::Alloc("a copy of the model"))?;
        // SAFETY: the copy is owned by this function alone until it is wrapped below, so the access is exclusive.
        edit(unsafe { raw.as_mut() });
        Ok(Model { raw })
    }

    pub fn sizes(&self) -> ModelSizes {
        ModelSizes {
            nq: self.nq(),
            nv: self.nv(),
            nu: self.nu(),
            nbody: self.nbody(),
            njnt: self.njnt(),
            ngeom: self.ngeom(),
        }
    }

    /// Simulation timestep in seconds (`opt.timestep`).
    pub fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }

    /// Gravity vector in the world frame (`opt.gravity`).
    pub fn gravity(&self) -> [f64; 3] {
        self.raw().opt.gravity
    }

    /// Numerical integrator code (`opt.integrator`, an `mjtIntegrator`).
    pub fn integrator(&self) -> i32 {
        self.raw().opt.integrator
    }

    model_slice!(
        /// Reference configuration (`qpos0`), the state `reset` returns to.
        qpos0: f64, nq * 1);
    model_slice!(body_parentid: i32, nbody * 1);
    model_slice!(
        /// The child of the world that each body's kinematic tree hangs from (0 for the world itself): the body
        /// whose `subtree_com` is the reference point of the body's `cvel` and `cfrc_ext`.
        body_rootid: i32, nbody * 1);
    model_slice!(body_jntnum: i32, nbody * 1);
    model_slice!(body_jntadr: i32, nbody * 1);
    model_slice!(body_geomnum: i32, nbody * 1);
    model_slice!(body_geomadr: i32, nbody * 1);
    model_slice!(body_pos: f64, nbody * 3);
    model_slice!(body_quat: f64, nbody * 4);
    model_slice!(body_mass: f64, nbody * 1);
    model_slice!(body_inertia: f64, nbody * 3);
    model_slice!(jnt_qposadr: i32, njnt * 1);
    model_slice!(jnt_dofadr: i32, njnt * 1);
    model_slice!(jnt_bodyid: i32, njnt * 1);
    model_slice!(jnt_limited: u8, njnt * 1);
    model_slice!(jnt_pos: f64, njnt * 3);
    model_slice!(jnt_axis: f64, njnt * 3);
    model_slice!(jnt_range: f64, njnt * 2);
    model_slice!(geom_bodyid: i32, ngeom * 1);
    model_slice!(geom_size: f64, ngeom * 3);
    model_slice!(geom_pos: f64, ngeom * 3);
    model_slice!(geom_rbound: f64, ngeom * 1);
    model_slice!(actuator_trnid: i32, nu * 2);
    model_slice!(actuator_gear: f64, nu * 6);
    model_slice!(actuator_ctrllimited: u8, nu * 1);
    model_slice!(actuator_ctrlrange: f64, nu * 2);

    /// Kind of joint `j`.
    pub fn joint_type(&self, j: usize) -> JointType {
        self.check_index(j, self.njnt(), "joint");
        // SAFETY: `j < njnt` and jnt_type has njnt entries.
        JointType::from_raw(unsafe { *self.raw().jnt_type.add(j) })
    }

    /// Shape of geom `g`.
    pub fn geom_type(&self, g: usize) -> GeomType {
        self.check_index(g, self.ngeom(), "geom");
        // SAFETY: `g < ngeom` and geom_type has ngeom entries.
        GeomType::from_raw(unsafe { *self.raw().geom_type.add(g) })
    }

    /// The joint an actuator drives, if it drives a joint.
    pub fn actuator_joint(&self, a: usize) -> Option<usize> {
        self.check_index(a, self.nu(), "actuator");
        // SAFETY: `a < nu` and actuator_trntype has nu entries.
        let kind = unsafe { *self.raw().actuator_trntype.add(a) } as u32;
        let is_joint = kind == sys::mjtTrn__mjTRN_JOINT || kind == sys::mjtTrn__mjTRN_JOINTINPARENT;
        is_joint.then(|| self.actuator_trnid()[2 * a] as usize)
    }

    /// Integrates positions along velocities for `dt` seconds in place (`mj_integratePos`): joint by joint, with
    /// quaternions of free and ball joints rotated on the unit sphere.
    pub fn integrate_pos(&self, qpos: &mut [f64], qvel: &[f64], dt: f64) -> SimResult<()> {
        for (what, expected, got) in [
            ("qpos", self.nq(), qpos.len()),
            ("qvel", self.nv(), qvel.len()),
        ] {
            if expected != got {
                return Err(SimError::Shape {
                    what,
                    expected,
                    got,
                });
            }
        }
        // SAFETY: the model is valid, `qpos` has nq and `qvel` nv elements (checked above), which is what
        // mj_integratePos reads and writes; it keeps no pointer after returning.
        unsafe { sys::mj_integratePos(self.as_ptr(), qpos.as_mut_ptr(), qvel.as_ptr(), dt) };
        Ok(())
    }

    /// Name of object `id` of `kind`, if it has one.
    pub fn name(&self, kind: ObjectKind, id: usize) -> Option<&str> {
        let count = match kind {
            ObjectKind::Body => self.nbody(),
            ObjectKind::Joint => self.njnt(),
            ObjectKind::Geom => self.ngeom(),
            ObjectKind::Actuator => self.nu(),
            ObjectKind::Camera => self.ncam(),
        };
        if id >= count {
            return None;
        }
        // SAFETY: `id` is in range for `kind`; the returned pointer is null or a NUL-terminated string inside the
        // model's name buffer, which lives as long as `self`.
        let ptr = unsafe { sys::mj_id2name(self.as_ptr(), kind.raw(), id as i32) };
        if ptr.is_null() {
            return None;
        }
        // SAFETY: see above.
        let name = unsafe { CStr::from_ptr(ptr) }.to_str().ok()?;
        (!name.is_empty()).then_some(name)
    }

    /// Index of the object of `kind` named `name`.
    pub fn id(&self, kind: ObjectKind, name: &str) -> SimResult<usize> {
        let unknown = || SimError::UnknownName {
            kind: kind.label(),
            name: name.to_string(),
        };
        let cname = CString::new(name).map_err(|_| unknown())?;
        // SAFETY: both pointers are valid and `cname` is NUL-terminated.
        let id = unsafe { sys::mj_name2id(self.as_ptr(), kind.raw(), cname.as_ptr()) };
        usize::try_from(id).map_err(|_| unknown())
    }

    fn check_index(&self, index: usize, count: usize, what: &str) {
        assert!(
            index < count,
            "{what} index {index} out of range (model has {count})"
        );
    }
}
