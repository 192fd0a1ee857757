//! Watching a trained policy's evaluation episodes state by state (what `coordigraph render` draws).
//!
//! The episodes are exactly those of `coordigraph eval --deterministic` with the same `--episodes` (and `--env`):
//! the same trainer, the same vectorised environment, seeds and batched policy calls. A watcher is shown the
//! simulator state of one episode after its reset and after every step, ending with the state the episode ended
//! in (before the automatic reset), so its returns equal `eval`'s episode for episode. Episode `i` is watched by
//! running the evaluation until slot `i` finishes, once per episode: simulation is cheap next to what a watcher
//! does with each state (rendering), and nothing has to be buffered.

use std::ops::ControlFlow;
use std::path::Path;

use anyhow::bail;

use super::train::{with_trainer, RunPolicy, TrainerJob, EVAL_INDEX};
use crate::envs::{EnvMaker, EnvSpec};
use crate::policy::Policy;
use crate::ppo::Trainer;
use crate::sim::Data;

/// One watched episode's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WatchedEpisode {
    /// Its index among the evaluation episodes (`eval`'s episode number).
    pub index: usize,
    pub episode_return: f64,
    pub length: usize,
}

/// What [`watch_run`] shows, episode by episode.
pub trait EpisodeWatcher {
    /// Episode `index` starts, on an environment described by `spec`.
    fn begin(&mut self, index: usize, spec: &EnvSpec) -> anyhow::Result<()>;
    /// A state of episode `index`: the first after the reset, then one after each step; the last is the state
    /// the episode ended in.
    fn state(&mut self, index: usize, data: &Data) -> anyhow::Result<()>;
    /// Episode `index` ended.
    fn end(&mut self, episode: &WatchedEpisode) -> anyhow::Result<()>;
}

/// Watches the first `episodes` deterministic evaluation episodes of the policy of the run in `dir` (its latest
/// checkpoint, or `checkpoint`), on its own environment or zero-shot on `env`.
pub fn watch_run(
    dir: &Path,
    checkpoint: Option<&Path>,
    episodes: usize,
    env: Option<&str>,
    watcher: &mut dyn EpisodeWatcher,
) -> anyhow::Result<Vec<WatchedEpisode>> {
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let mut policy = RunPolicy::open(dir, checkpoint, env, "render")?;
    // The episodes do not depend on the thread count (each slot steps on its own); one thread keeps the watcher's
    // work and the simulation on this thread and spares the cores.
    policy.config.run.threads = 1;
    let context = policy.describe("running");
    with_trainer(
        &policy.config,
        WatchEpisodes {
            policy: &policy,
            episodes,
            watcher,
        },
    )
    .map_err(|error| error.context(context))
}

struct WatchEpisodes<'a> {
    policy: &'a RunPolicy,
    episodes: usize,
    watcher: &'a mut dyn EpisodeWatcher,
}

impl TrainerJob for WatchEpisodes<'_> {
    type Output = Vec<WatchedEpisode>;
    fn run<P: Policy>(
        self,
        mut trainer: Trainer<P>,
        _: &EnvMaker,
    ) -> anyhow::Result<Vec<WatchedEpisode>> {
        self.policy.load_into(&mut trainer)?;
        (0..self.episodes)
            .map(|index| watch_episode(&mut trainer, self.episodes, index, self.watcher))
            .collect()
    }
}

/// Runs the evaluation until slot `index` has finished its first episode, showing that slot's states.
fn watch_episode<P: Policy>(
    trainer: &mut Trainer<P>,
    episodes: usize,
    index: usize,
    watcher: &mut dyn EpisodeWatcher,
) -> anyhow::Result<WatchedEpisode> {
    let mut failure = None;
    let mut started = false;
    let results = trainer.evaluate_watched(episodes, true, EVAL_INDEX, &mut |envs| {
        let (data, finished) = match envs.final_data(index) {
            Some(data) => (data, true),
            None => (envs.env(index).data(), false),
        };
        let shown = (|| {
            if !started {
                started = true;
                watcher.begin(index, envs.spec())?;
            }
            watcher.state(index, data)
        })();
        match shown {
            Err(error) => {
                failure = Some(error);
                ControlFlow::Break(())
            }
            Ok(()) if finished => ControlFlow::Break(()),
            Ok(()) => ControlFlow::Continue(()),
        }
    })?;
    if let Some(error) = failure {
        return Err(error);
    }
    let Some((episode_return, length)) = results[index] else {
        bail!("evaluation episode {index} did not finish");
    };
    let episode = WatchedEpisode {
        index,
        episode_return,
        length,
    };
    watcher.end(&episode)?;
    Ok(episode)
}
