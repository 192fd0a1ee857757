//! Offscreen rendering of simulation states to RGB frames with MuJoCo's own renderer.
//!
//! A [`Renderer`] owns a headless OpenGL context (OSMesa, see `gl.rs`), MuJoCo's GPU-side resources for one model
//! (`mjrContext`), an abstract scene (`mjvScene`) and a camera. [`Renderer::render`] copies the given state into a
//! scratch `mjData` (so that rendering never touches the simulation it shows), builds the scene from it, renders
//! it into MuJoCo's offscreen framebuffer and reads the pixels back, top row first.
//!
//! The offscreen framebuffer's size is fixed when the context is made, from the model's `<visual><global
//! offwidth offheight>` (640×480 by default): the renderer makes its GPU resources from a private copy of the model
//! with those raised to the frame size, so any size up to [`MAX_FRAME_SIDE`] works with an unchanged model.

use std::marker::PhantomData;
use std::sync::Arc;

use mujoco_sys as sys;

use super::data::Data;
use super::error::{RenderError, RenderResult};
use super::gl::GlContext;
use super::model::{Model, ObjectKind};

/// Largest frame width or height accepted (every software or hardware GL supports 4096-pixel framebuffers).
pub const MAX_FRAME_SIDE: u32 = 4096;
/// Body names the default tracking camera follows, first match wins: the gym agents' and the centipedes' root.
const TRACKED_BODIES: [&str; 2] = ["torso", "torso_0"];
/// Tracking-camera distance in units of the model's extent, and its angles (degrees): a side view from slightly
/// above, as gym's MuJoCo agents are shown.
const TRACK_DISTANCE: f64 = 1.0;
const TRACK_AZIMUTH: f64 = 90.0;
const TRACK_ELEVATION: f64 = -20.0;

/// Where the picture is taken from.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum CameraView {
    /// A camera that follows the agent's centre of mass from the side: it tracks the subtree of the body named
    /// `torso` (gym's agents) or `torso_0` (the centipedes' front torso, the root of their tree), else the first
    /// body under the world.
    #[default]
    Tracking,
    /// A camera defined in the model (`<camera name=...>`), with its own mode (fixed, tracking, targeting).
    Named(String),
}

/// Frame size, camera and style.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RenderSettings {
    pub width: u32,
    pub height: u32,
    pub camera: CameraView,
    /// No floor reflections, no skybox and no anti-aliasing: flat areas and few colours, which a GIF's LZW
    /// compresses several times better.
    pub plain: bool,
}

impl RenderSettings {
    /// Checks the frame size.
    pub fn check(&self) -> RenderResult<()> {
        let valid = |side: u32| (1..=MAX_FRAME_SIDE).contains(&side);
        if valid(self.width) && valid(self.height) {
            Ok(())
        } else {
            Err(RenderError::Size {
                width: self.width,
                height: self.height,
                max: MAX_FRAME_SIDE,
            })
        }
    }
}

/// Renders states of one model. Bound to the thread that made it (its OpenGL context is), so not `Send`.
pub struct Renderer {
    // Field order is drop order: MuJoCo's GPU resources are freed (in `drop`, with the context current) before
    // the context itself goes.
    scene: Box<sys::mjvScene>,
    context: Box<sys::mjrContext>,
    gl: GlContext,
    /// The model with its offscreen size raised, which the GPU resources were made from.
    _context_model: Model,
    model: Arc<Model>,
    scratch: Data,
    camera: sys::mjvCamera,
    option: sys::mjvOption,
    perturb: sys::mjvPerturb,
    viewport: sys::mjrRect,
    /// The frame read back (RGB, rows bottom-up as OpenGL gives them) and the same flipped top-down.
    raw: Vec<u8>,
    frame: Vec<u8>,
    _not_send: PhantomData<*const ()>,
}

impl Renderer {
    /// Makes a renderer for states of `model`. Fails with what to install when no OpenGL context can be made, and
    /// on a frame size out of range or a camera the model does not have.
    pub fn new(model: Arc<Model>, settings: &RenderSettings) -> RenderResult<Renderer> {
        settings.check()?;
        let camera = camera_for(&model, &settings.camera)?;
        let (width, height) = (settings.width as i32, settings.height as i32);
        let context_model = model.copy_with(|m| {
            m.vis.global.offwidth = m.vis.global.offwidth.max(width);
            m.vis.global.offheight = m.vis.global.offheight.max(height);
            if settings.plain {
                // No multisampling: hard edges, so far fewer distinct colours for a GIF palette.
                m.vis.quality.offsamples = 0;
            }
        })?;
        let mut gl = GlContext::new(settings.width, settings.height)?;
        gl.make_current()?;
        let scratch = Data::new(model.clone())?;

        // SAFETY: zeroed memory is a valid value of these plain C structs (numbers, arrays and null pointers), and
        // the mj*_default* calls then set every field to MuJoCo's defaults.
        let (mut scene, mut context, option, perturb) = unsafe {
            let mut scene = Box::new(std::mem::zeroed::<sys::mjvScene>());
            let mut context = Box::new(std::mem::zeroed::<sys::mjrContext>());
            let mut option = std::mem::zeroed::<sys::mjvOption>();
            let mut perturb = std::mem::zeroed::<sys::mjvPerturb>();
            sys::mjv_defaultScene(scene.as_mut());
            sys::mjr_defaultContext(context.as_mut());
            sys::mjv_defaultOption(&mut option);
            sys::mjv_defaultPerturb(&mut perturb);
            (scene, context, option, perturb)
        };
        let max_geoms = (2 * model.ngeom() + 1000) as i32;
        // SAFETY: the model is valid and the scene was default-initialised; mjv_makeScene allocates its buffers
        // (freed in `drop`). The GL context is current on this thread, which is what mjr_makeContext draws its
        // resources into (it loads the GL entry points from the current context's library), and the context
        // model's offscreen size covers the frame. Allocation failures inside are MuJoCo fatal errors (reported,
        // then abort), not undefined behaviour.
        unsafe {
            sys::mjv_makeScene(model.as_ptr(), scene.as_mut(), max_geoms);
            sys::mjr_makeContext(
                context_model.as_ptr(),
                context.as_mut(),
                sys::mjtFontScale__mjFONTSCALE_100 as i32,
            );
            sys::mjr_setBuffer(sys::mjtFramebuffer__mjFB_OFFSCREEN as i32, context.as_mut());
        }
        if settings.plain {
            for flag in [
                sys::mjtRndFlag__mjRND_REFLECTION,
                sys::mjtRndFlag__mjRND_SKYBOX,
            ] {
                scene.flags[flag as usize] = 0;
            }
        }
        let renderer = Renderer {
            scene,
            context,
            gl,
            _context_model: context_model,
            model,
            scratch,
            camera,
            option,
            perturb,
            viewport: sys::mjrRect {
                left: 0,
                bottom: 0,
                width,
                height,
            },
            raw: vec![0; 3 * settings.width as usize * settings.height as usize],
            frame: vec![0; 3 * settings.width as usize * settings.height as usize],
            _not_send: PhantomData,
        };
        let (off_width, off_height) = (renderer.context.offWidth, renderer.context.offHeight);
        if renderer.context.currentBuffer != sys::mjtFramebuffer__mjFB_OFFSCREEN as i32
            || off_width < width
            || off_height < height
        {
            return Err(RenderError::Context {
                message: format!(
                    "MuJoCo's offscreen framebuffer is {off_width}×{off_height}, the frame needs {width}×{height}"
                ),
            });
        }
        Ok(renderer)
    }

    /// The model this renderer draws.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub fn width(&self) -> u32 {
        self.viewport.width as u32
    }

    pub fn height(&self) -> u32 {
        self.viewport.height as u32
    }

    /// Renders `data` (a state of this renderer's model) and returns the frame: RGB bytes, `width × height × 3`,
    /// top row first. The state is copied, never changed.
    pub fn render(&mut self, data: &Data) -> RenderResult<&[u8]> {
        if !Arc::ptr_eq(data.model(), &self.model) {
            return Err(RenderError::ModelMismatch);
        }
        self.scratch.copy_from(data)?;
        self.gl.make_current()?;
        // SAFETY: model, scratch data (made from this model), option, perturbation, camera and scene are valid and
        // were initialised above; the scene was made for this model. The GL context that the mjrContext was made
        // in is current on this thread (made current just above; the renderer is not Send). `raw` holds exactly
        // viewport width × height × 3 bytes, what mjr_readPixels writes for an RGB read; the depth pointer is null
        // (not read).
        unsafe {
            sys::mjv_updateScene(
                self.model.as_ptr(),
                self.scratch.as_mut_ptr(),
                &self.option,
                &self.perturb,
                &mut self.camera,
                sys::mjtCatBit__mjCAT_ALL as i32,
                self.scene.as_mut(),
            );
            sys::mjr_setBuffer(
                sys::mjtFramebuffer__mjFB_OFFSCREEN as i32,
                self.context.as_mut(),
            );
            sys::mjr_render(self.viewport, self.scene.as_mut(), self.context.as_ref());
            sys::mjr_readPixels(
                self.raw.as_mut_ptr(),
                std::ptr::null_mut(),
                self.viewport,
                self.context.as_ref(),
            );
        }
        let row = 3 * self.width() as usize;
        for (top_down, bottom_up) in self
            .frame
            .chunks_exact_mut(row)
            .zip(self.raw.chunks_exact(row).rev())
        {
            top_down.copy_from_slice(bottom_up);
        }
        Ok(&self.frame)
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // The context must be current to free its GPU objects; if it cannot be made current, the objects die
        // with the context (destroyed right after) and only the CPU-side buffers need freeing, which
        // mjr_freeContext also does.
        let _ = self.gl.make_current();
        // SAFETY: the scene and context were made by mjv_makeScene / mjr_makeContext and are freed exactly once,
        // here, before the GL context they belong to is destroyed (field order).
        unsafe {
            sys::mjr_freeContext(self.context.as_mut());
            sys::mjv_freeScene(self.scene.as_mut());
        }
    }
}

/// The camera for `view`, or why the model has none.
fn camera_for(model: &Model, view: &CameraView) -> RenderResult<sys::mjvCamera> {
    // SAFETY: zeroed is a valid mjvCamera (numbers only), then set to MuJoCo's defaults.
    let mut camera = unsafe {
        let mut camera = std::mem::zeroed::<sys::mjvCamera>();
        sys::mjv_defaultCamera(&mut camera);
        camera
    };
    match view {
        CameraView::Tracking => {
            let body = TRACKED_BODIES
                .iter()
                .find_map(|name| model.id(ObjectKind::Body, name).ok())
                .or((model.nbody() > 1).then_some(1))
                .ok_or(RenderError::NoBody)?;
            camera.type_ = sys::mjtCamera__mjCAMERA_TRACKING as i32;
            camera.trackbodyid = body as i32;
            camera.distance = TRACK_DISTANCE * model.extent();
            camera.azimuth = TRACK_AZIMUTH;
            camera.elevation = TRACK_ELEVATION;
        }
        CameraView::Named(name) => {
            let id =
                model
                    .id(ObjectKind::Camera, name)
                    .map_err(|_| RenderError::UnknownCamera {
                        name: name.clone(),
                        known: (0..model.ncam())
                            .map(|c| {
                                model
                                    .name(ObjectKind::Camera, c)
                                    .map_or_else(|| format!("#{c} (unnamed)"), str::to_string)
                            })
                            .collect(),
                    })?;
            camera.type_ = sys::mjtCamera__mjCAMERA_FIXED as i32;
            camera.fixedcamid = id as i32;
        }
    }
    Ok(camera)
}
