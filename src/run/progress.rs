//! Training progress for a person watching: a live bar on a terminal, otherwise a plain line every few
//! iterations (for logs and CI), e.g.
//!
//! `iter 12/488 step 24576 return 812.3 len 230 sps 11234 lr 2.9e-4 kl 0.008`

use std::io::{IsTerminal, Write};

use indicatif::{ProgressBar, ProgressStyle};

/// What one iteration reports.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ProgressUpdate {
    pub iteration: u64,
    pub global_step: u64,
    /// Mean return and length of the episodes that ended this iteration; `None` when none did.
    pub episodic_return: Option<f64>,
    pub episodic_length: Option<f64>,
    pub steps_per_second: f64,
    pub learning_rate: f64,
    pub approx_kl: Option<f64>,
}

enum Display {
    Bar(ProgressBar),
    Lines {
        out: Box<dyn Write + Send>,
        every: u64,
    },
}

/// Reports iterations as they finish.
pub struct Progress {
    display: Display,
    total_iterations: u64,
    /// The latest return seen, which the bar keeps showing through iterations where no episode ended.
    last_return: Option<f64>,
}

impl Progress {
    /// A bar when stderr is a terminal, else lines on stderr every `log_every` iterations.
    pub fn new(total_iterations: u64, total_steps: u64, log_every: u64) -> Progress {
        if std::io::stderr().is_terminal() {
            Progress::bar(total_iterations, total_steps)
        } else {
            Progress::lines(Box::new(std::io::stderr()), total_iterations, log_every)
        }
    }

    /// A bar over environment steps, drawn on stderr.
    pub fn bar(total_iterations: u64, total_steps: u64) -> Progress {
        let bar = ProgressBar::new(total_steps).with_style(
            ProgressStyle::with_template(
                "[{elapsed_precise}] {wide_bar} {human_pos}/{human_len} steps (eta {eta}) {msg}",
            )
            .expect("the template is valid"),
        );
        Progress {
            display: Display::Bar(bar),
            total_iterations,
            last_return: None,
        }
    }

    /// Plain lines on `out`: every `log_every`-th iteration and the last one.
    pub fn lines(out: Box<dyn Write + Send>, total_iterations: u64, log_every: u64) -> Progress {
        Progress {
            display: Display::Lines {
                out,
                every: log_every.max(1),
            },
            total_iterations,
            last_return: None,
        }
    }

    /// Reports a finished iteration.
    pub fn update(&mut self, update: &ProgressUpdate) {
        self.last_return = update.episodic_return.or(self.last_return);
        match &mut self.display {
            Display::Bar(bar) => {
                bar.set_position(update.global_step);
                bar.set_message(format!(
                    "iter {}/{} return {} sps {:.0}",
                    update.iteration,
                    self.total_iterations,
                    optional(self.last_return, 1),
                    update.steps_per_second
                ));
            }
            Display::Lines { out, every } => {
                if update.iteration % *every == 0 || update.iteration == self.total_iterations {
                    // Progress is advisory: a closed stderr must not stop training.
                    let _ = writeln!(out, "{}", format_line(update, self.total_iterations));
                }
            }
        }
    }

    /// Prints a message (an evaluation result, a warning) without tearing the bar.
    pub fn println(&mut self, message: &str) {
        match &mut self.display {
            Display::Bar(bar) => bar.println(message),
            Display::Lines { out, .. } => {
                let _ = writeln!(out, "{message}");
            }
        }
    }

    /// Leaves the bar's final state on screen.
    pub fn finish(self) {
        match self.display {
            Display::Bar(bar) => bar.finish(),
            Display::Lines { mut out, .. } => {
                let _ = out.flush();
            }
        }
    }
}

/// The plain progress line; `-` stands for values the iteration did not have.
pub fn format_line(update: &ProgressUpdate, total_iterations: u64) -> String {
    format!(
        "iter {}/{} step {} return {} len {} sps {:.0} lr {:.1e} kl {}",
        update.iteration,
        total_iterations,
        update.global_step,
        optional(update.episodic_return, 1),
        optional(update.episodic_length, 0),
        update.steps_per_second,
        update.learning_rate,
        optional(update.approx_kl, 3),
    )
}

fn optional(value: Option<f64>, decimals: usize) -> String {
    value.map_or_else(|| "-".to_string(), |value| format!("{value:.decimals$}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A writer the test can read back after `Progress` has taken ownership of it.
    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);

    impl Write for Shared {
        fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(bytes);
            Ok(bytes.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn update(iteration: u64) -> ProgressUpdate {
        ProgressUpdate {
            iteration,
            global_step: iteration * 2048,
            episodic_return: Some(812.34),
            episodic_length: Some(230.2),
            steps_per_second: 11234.4,
            learning_rate: 2.9e-4,
            approx_kl: Some(0.0081),
        }
    }

    #[test]
    fn the_line_has_every_field() {
        assert_eq!(
            format_line(&update(12), 488),
            "iter 12/488 step 24576 return 812.3 len 230 sps 11234 lr 2.9e-4 kl 0.008"
        );
        let empty = ProgressUpdate {
            episodic_return: None,
            episodic_length: None,
            approx_kl: None,
            ..update(1)
        };
        assert_eq!(
            format_line(&empty, 488),
            "iter 1/488 step 2048 return - len - sps 11234 lr 2.9e-4 kl -"
        );
    }

    #[test]
    fn lines_come_every_log_every_iterations_and_at_the_end() {
        let out = Shared::default();
        let mut progress = Progress::lines(Box::new(out.clone()), 7, 3);
        for iteration in 1..=7 {
            progress.update(&update(iteration));
        }
        progress.println("eval return 900.0 ± 10.0");
        progress.finish();
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        let iterations: Vec<&str> = text
            .lines()
            .map(|line| line.split(' ').nth(1).unwrap())
            .collect();
        assert_eq!(iterations, ["3/7", "6/7", "7/7", "return"]);
    }

    #[test]
    fn the_bar_follows_steps() {
        let mut progress = Progress::bar(4, 8192);
        progress.update(&update(1));
        let Display::Bar(bar) = &progress.display else {
            panic!("a bar")
        };
        assert_eq!(bar.position(), 2048);
        assert!(bar.message().contains("return 812.3"));
        progress.update(&ProgressUpdate {
            episodic_return: None,
            ..update(2)
        });
        let Display::Bar(bar) = &progress.display else {
            panic!("a bar")
        };
        assert!(
            bar.message().contains("iter 2/4 return 812.3"),
            "{}",
            bar.message()
        );
        progress.finish();
    }
}
