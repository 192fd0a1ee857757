//! The agents' MJCF files. The committed files under `models/` are embedded in the binary, so it runs from any
//! directory; a config's `model` key loads a user's file instead.

use std::path::Path;
use std::sync::Arc;

use super::error::EnvResult;
use crate::sim::Model;

/// `models/<file>` → its text, for every committed model.
pub const BUILTIN_MODELS: &[(&str, &str)] = &[
    ("hopper.xml", include_str!("../../models/hopper.xml")),
    ("walker2d.xml", include_str!("../../models/walker2d.xml")),
    (
        "half_cheetah.xml",
        include_str!("../../models/half_cheetah.xml"),
    ),
    ("humanoid.xml", include_str!("../../models/humanoid.xml")),
    (
        "centipede_four.xml",
        include_str!("../../models/centipede_four.xml"),
    ),
    (
        "centipede_six.xml",
        include_str!("../../models/centipede_six.xml"),
    ),
    (
        "centipede_ten.xml",
        include_str!("../../models/centipede_ten.xml"),
    ),
];

/// The embedded text of `models/<file>`.
pub fn builtin_xml(file: &str) -> Option<&'static str> {
    BUILTIN_MODELS
        .iter()
        .find(|(name, _)| *name == file)
        .map(|(_, xml)| *xml)
}

/// Loads the user's `path` if given, else the built-in `models/<builtin>`; returns the model and where it came from.
pub fn load_model(
    env: &str,
    builtin: &str,
    path: Option<&Path>,
) -> EnvResult<(Arc<Model>, String)> {
    if let Some(path) = path {
        return Ok((
            Arc::new(Model::from_xml_path(path)?),
            path.display().to_string(),
        ));
    }
    let xml = builtin_xml(builtin).ok_or_else(|| super::error::EnvError::Model {
        env: env.to_string(),
        message: format!("no built-in model models/{builtin}"),
    })?;
    Ok((
        Arc::new(Model::from_xml_str(xml)?),
        format!("models/{builtin}"),
    ))
}
