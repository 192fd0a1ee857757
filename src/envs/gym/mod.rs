//! The four gym MuJoCo agents of the paper, with gymnasium v4 semantics (which keep -v2's definitions).

mod half_cheetah;
mod humanoid;
mod planar;

pub use half_cheetah::{half_cheetah, HalfCheetah, HalfCheetahConfig, HalfCheetahTask};
pub use humanoid::{humanoid, Humanoid, HumanoidConfig, HumanoidTask};
pub use planar::{hopper, walker2d, PlanarConfig, PlanarTask, PlanarWalker};
