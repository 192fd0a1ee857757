//! An error followed by its causes on one line, as anyhow's `{:#}` prints it.
//!
//! The crate's error types keep their cause out of their own message and expose it as `source()` instead, so that
//! `{:#}` prints it once. Where such an error is turned into text without anyhow (a warning, a message inside
//! another error), format it through [`ErrorChain`] so that the cause is not lost.

use std::error::Error;
use std::fmt;

/// Displays `error: cause: cause's cause ...`.
#[derive(Clone, Copy)]
pub struct ErrorChain<'a>(pub &'a dyn Error);

impl fmt::Display for ErrorChain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut cause = self.0.source();
        while let Some(error) = cause {
            write!(f, ": {error}")?;
            cause = error.source();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::ErrorChain;

    #[derive(Debug, thiserror::Error)]
    #[error("outer")]
    struct Outer {
        source: std::io::Error,
    }

    #[test]
    fn causes_follow_the_message() {
        let error = Outer {
            source: std::io::Error::other("inner"),
        };
        assert_eq!(ErrorChain(&error).to_string(), "outer: inner");
        assert_eq!(
            ErrorChain(&std::io::Error::other("alone")).to_string(),
            "alone"
        );
    }
}
