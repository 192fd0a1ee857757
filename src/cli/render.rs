//! `coordigraph render`: a trained policy's deterministic evaluation episodes, or a given trajectory, drawn by
//! MuJoCo's renderer offscreen and written as an MP4, a GIF or numbered PNG frames.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use super::replay::read_actions;
use super::video::{FrameSink, Output};
use crate::envs::{make_env, EnvSpec};
use crate::run::{watch_run, EpisodeWatcher, InitialState, WatchedEpisode};
use crate::sim::{CameraView, Data, RenderSettings, Renderer};

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["run", "init"])))]
#[command(group(clap::ArgGroup::new("output").required(true).args(["out", "frames"])))]
pub struct RenderArgs {
    /// Run directory whose policy to render (its latest checkpoint, or --checkpoint), acting deterministically:
    /// the episodes of `coordigraph eval --deterministic` with the same --episodes and --env.
    #[arg(long, conflicts_with_all = ["init", "actions", "env_config"])]
    run: Option<PathBuf>,
    /// A checkpoint file of the run to use instead of its latest.
    #[arg(long, requires = "run")]
    checkpoint: Option<PathBuf>,
    /// Evaluation episodes to render, one after another.
    #[arg(long, default_value_t = 1, requires = "run")]
    episodes: usize,
    /// With --run: render zero-shot on this environment (as `eval --env`). With --init: the environment of the
    /// trajectory (required).
    #[arg(long)]
    env: Option<String>,
    /// JSON file `{"qpos": [...], "qvel": [...]}`: render the trajectory from this state (the formats of `replay`).
    #[arg(long, requires = "actions")]
    init: Option<PathBuf>,
    /// With --init: file with one JSON array of actions per line.
    #[arg(long, requires = "init")]
    actions: Option<PathBuf>,
    /// With --init: environment settings as a JSON object, as for `replay`.
    #[arg(long, requires = "init")]
    env_config: Option<String>,
    /// Video file to write: FILE.mp4 (H.264, needs ffmpeg) or FILE.gif.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Directory to write numbered PNG frames into (frame_000000.png, ...) instead of a video.
    #[arg(long)]
    frames: Option<PathBuf>,
    #[arg(long, default_value_t = 640)]
    width: u32,
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// Frames per second of the video, in real time: a state is drawn every 1/FPS simulated seconds (default and
    /// at most: the environment's control rate, every state). A GIF keeps at most 50 frames a second, the
    /// fastest that GIF viewers show.
    #[arg(long)]
    fps: Option<f64>,
    /// A camera of the model, by name (default: a camera tracking the agent's torso from the side).
    #[arg(long)]
    camera: Option<String>,
    /// Render only the first SECONDS of simulated time of each episode (the episode still runs to its end, and
    /// its full return is printed).
    #[arg(long)]
    seconds: Option<f64>,
    /// Draw without floor reflections, skybox and anti-aliasing: flatter frames, a smaller GIF.
    #[arg(long)]
    plain: bool,
    /// A GIF's palette size per frame, 2 to 256 (default 256): fewer colours, a smaller file.
    #[arg(long)]
    colors: Option<usize>,
}

pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    let settings = RenderSettings {
        width: args.width,
        height: args.height,
        camera: args
            .camera
            .clone()
            .map_or(CameraView::Tracking, CameraView::Named),
        plain: args.plain,
    };
    settings.check()?;
    for (flag, value) in [("--fps", args.fps), ("--seconds", args.seconds)] {
        if let Some(value) = value {
            if !(value.is_finite() && value > 0.0) {
                bail!("{flag} must be a positive number, not {value}");
            }
        }
    }
    let output = Output::from_args(args.out.as_deref(), args.frames.as_deref(), args.colors)?;
    output.prepare()?;
    let mut frames = FrameWriter {
        settings,
        output: &output,
        fps: args.fps,
        seconds: args.seconds,
        renderer: None,
        sink: None,
        progress: None,
        dt: 1.0,
        frame_rate: 1.0,
        states_this_episode: 0,
        frames_this_episode: 0,
        counted_this_episode: 0,
        state_limit: usize::MAX,
    };
    let rendered = match &args.run {
        Some(dir) => render_run(&args, dir, &mut frames),
        None => render_trajectory(&args, &mut frames),
    }
    .and_then(|()| frames.finish());
    match rendered {
        Ok(count) => {
            println!("wrote {count} frames to {}", output.path().display());
            Ok(())
        }
        Err(error) => {
            output.discard();
            Err(error)
        }
    }
}

fn render_run(
    args: &RenderArgs,
    dir: &std::path::Path,
    frames: &mut FrameWriter,
) -> anyhow::Result<()> {
    let episodes = watch_run(
        dir,
        args.checkpoint.as_deref(),
        args.episodes,
        args.env.as_deref(),
        frames,
    )?;
    frames.clear_progress();
    let total: f64 = episodes.iter().map(|e| e.episode_return).sum();
    let on = args
        .env
        .as_deref()
        .map(|e| format!(" on {e}"))
        .unwrap_or_default();
    println!(
        "{}{on}: return {:.3} (mean) over {} rendered deterministic episodes",
        dir.display(),
        total / episodes.len() as f64,
        episodes.len()
    );
    Ok(())
}

fn render_trajectory(args: &RenderArgs, frames: &mut FrameWriter) -> anyhow::Result<()> {
    let (Some(init_path), Some(actions_path)) = (&args.init, &args.actions) else {
        bail!("a trajectory needs both --init STATE.json and --actions ACTIONS.jsonl");
    };
    let Some(env_name) = &args.env else {
        bail!("rendering a trajectory needs --env NAME (the environment it was recorded on)");
    };
    let mut env = make_env(
        env_name,
        &super::parse_env_config(args.env_config.as_deref())?,
    )?;
    let init = InitialState::read(init_path)?;
    let actions = read_actions(actions_path)?.collect::<anyhow::Result<Vec<_>>>()?;
    let mut obs = vec![0.0; env.spec().obs_dim];
    env.set_state(&init.qpos, &init.qvel, &mut obs)
        .with_context(|| format!("initial state from {}", init_path.display()))?;
    let spec = env.spec().clone();
    frames.begin_episode(&spec, actions.len() + 1)?;
    frames.state(env.data())?;
    let mut total = 0.0;
    for (number, action) in &actions {
        let transition = env
            .step(action, &mut obs)
            .with_context(|| format!("{} line {number}", actions_path.display()))?;
        total += transition.reward;
        frames.state(env.data())?;
    }
    frames.clear_progress();
    println!(
        "trajectory {} on {env_name}: return {total:.3} over {} steps",
        actions_path.display(),
        actions.len()
    );
    Ok(())
}

/// Renders states and feeds the frames to the output, with a progress bar on a terminal.
struct FrameWriter<'a> {
    settings: RenderSettings,
    output: &'a Output,
    fps: Option<f64>,
    seconds: Option<f64>,
    /// The renderer of the model being shown; remade when states of another model arrive (each evaluation
    /// episode runs on freshly built environments).
    renderer: Option<Renderer>,
    sink: Option<Box<dyn FrameSink>>,
    progress: Option<ProgressBar>,
    /// The episode's control period (seconds per step) and the video's frame rate.
    dt: f64,
    frame_rate: f64,
    /// States of this episode seen so far, and frames drawn from them.
    states_this_episode: usize,
    frames_this_episode: usize,
    /// States the progress bar counted for this episode (before its length was known).
    counted_this_episode: usize,
    /// States to consider per episode (from --seconds).
    state_limit: usize,
}

impl FrameWriter<'_> {
    /// Starts an episode of at most `max_states` states on an environment described by `spec`.
    fn begin_episode(&mut self, spec: &EnvSpec, max_states: usize) -> anyhow::Result<()> {
        let control_rate = 1.0 / spec.dt;
        let frame_rate = self.fps.unwrap_or(control_rate);
        if frame_rate > control_rate * (1.0 + 1e-9) {
            bail!(
                "--fps {frame_rate} is above {}'s control rate of {control_rate} steps a second: at most one frame \
                 per step",
                spec.name
            );
        }
        (self.dt, self.frame_rate) = (spec.dt, frame_rate);
        self.states_this_episode = 0;
        self.frames_this_episode = 0;
        self.state_limit = match self.seconds {
            // The first state is the initial one, then one per control step of `dt` seconds.
            Some(seconds) => (seconds / spec.dt + 1e-9).floor() as usize + 1,
            None => usize::MAX,
        };
        if self.sink.is_none() {
            self.sink = Some(self.output.open(
                self.settings.width,
                self.settings.height,
                frame_rate,
            )?);
        }
        self.counted_this_episode = max_states.min(self.state_limit);
        let states = self.counted_this_episode as u64;
        match &self.progress {
            Some(bar) => bar.inc_length(states),
            None if std::io::stderr().is_terminal() => {
                let bar = ProgressBar::new(states).with_style(
                    ProgressStyle::with_template(
                        "[{elapsed_precise}] {wide_bar} {pos}/{len} states (eta {eta}) {msg}",
                    )
                    .expect("the template is valid"),
                );
                self.progress = Some(bar);
            }
            None => {}
        }
        Ok(())
    }

    /// Renders one state and writes the frame, unless it is past the --seconds limit or between two frames of a
    /// frame rate below the control rate.
    fn state(&mut self, data: &Data) -> anyhow::Result<()> {
        let index = self.states_this_episode;
        if index >= self.state_limit {
            return Ok(());
        }
        self.states_this_episode += 1;
        if let Some(bar) = &self.progress {
            bar.inc(1);
        }
        // Frame k shows the first state at or after k / frame_rate seconds.
        let due =
            index as f64 * self.dt * self.frame_rate + 1e-9 >= self.frames_this_episode as f64;
        if !due {
            return Ok(());
        }
        self.frames_this_episode += 1;
        let stale = self
            .renderer
            .as_ref()
            .is_none_or(|renderer| !Arc::ptr_eq(renderer.model(), data.model()));
        if stale {
            // Free the old model's renderer (and its GL context) before making the next.
            self.renderer = None;
            self.renderer = Some(Renderer::new(data.model().clone(), &self.settings)?);
        }
        let renderer = self.renderer.as_mut().expect("made above");
        let frame = renderer.render(data)?;
        self.sink
            .as_mut()
            .expect("an episode begins before its states")
            .push(frame)
    }

    /// Ends an episode: the bar drops the frames it had counted for steps the episode did not take.
    fn end_episode(&mut self) {
        if let Some(bar) = &self.progress {
            let unused = self
                .counted_this_episode
                .saturating_sub(self.states_this_episode);
            bar.set_length(bar.length().unwrap_or(0).saturating_sub(unused as u64));
        }
    }

    fn clear_progress(&mut self) {
        if let Some(bar) = self.progress.take() {
            bar.finish_and_clear();
        }
    }

    /// Completes the output; returns the number of frames it holds.
    fn finish(&mut self) -> anyhow::Result<usize> {
        self.clear_progress();
        self.renderer = None;
        match self.sink.take() {
            Some(sink) => sink.finish(),
            None => bail!("nothing was rendered"),
        }
    }
}

impl EpisodeWatcher for FrameWriter<'_> {
    fn begin(&mut self, _index: usize, spec: &EnvSpec) -> anyhow::Result<()> {
        self.begin_episode(spec, spec.max_episode_steps + 1)
    }

    fn state(&mut self, _index: usize, data: &Data) -> anyhow::Result<()> {
        FrameWriter::state(self, data)
    }

    fn end(&mut self, episode: &WatchedEpisode) -> anyhow::Result<()> {
        self.end_episode();
        let line = format!(
            "episode {:>4}  return {:>10.3}  length {:>5}",
            episode.index, episode.episode_return, episode.length
        );
        match &self.progress {
            Some(bar) => bar.suspend(|| println!("{line}")),
            None => println!("{line}"),
        }
        Ok(())
    }
}
