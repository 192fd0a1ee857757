//! `coordigraph render`: a trajectory drawn offscreen (OSMesa) to PNG frames that show the body and follow its
//! motion, the same pixels for the same input, MP4 (counted by ffprobe) and GIF frame counts, a trained run's
//! episodes with `eval`'s returns, and clear errors for bad input. Needs libosmesa6 and ffmpeg, which
//! scripts/install-deps.sh installs (CI runs it first).

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{cli_fails, cli_ok, parity_fixture, repo_path, rows, TINY_TRAINING};
use serde_json::json;

const WIDTH: u32 = 96;
const HEIGHT: u32 = 72;

fn s(path: &Path) -> &str {
    path.to_str().expect("UTF-8 temp path")
}

/// The hopper parity fixture's first case: its initial state and first `steps` actions, as `replay` reads them.
fn hopper_trajectory(dir: &Path, steps: usize) -> (PathBuf, PathBuf) {
    let case = parity_fixture("hopper")["cases"][0].clone();
    let init = dir.join("init.json");
    std::fs::write(
        &init,
        json!({"qpos": case["qpos"], "qvel": case["qvel"]}).to_string(),
    )
    .unwrap();
    let actions = dir.join("actions.jsonl");
    let all = rows(&case["actions"]);
    assert!(all.len() >= steps, "the fixture has {} actions", all.len());
    let lines: Vec<String> = all[..steps]
        .iter()
        .map(|a| serde_json::to_string(a).unwrap())
        .collect();
    std::fs::write(&actions, lines.join("\n") + "\n").unwrap();
    (init, actions)
}

/// `render` of the trajectory with `extra` arguments (an output among them) at WIDTH × HEIGHT.
fn render_trajectory(init: &Path, actions: &Path, extra: &[&str]) -> common::CliRun {
    let (w, h) = (WIDTH.to_string(), HEIGHT.to_string());
    let mut args = vec![
        "render",
        "--env",
        "hopper",
        "--init",
        s(init),
        "--actions",
        s(actions),
        "--width",
        &w,
        "--height",
        &h,
    ];
    args.extend(extra);
    cli_ok(&args)
}

/// Decodes `frame_000000.png`, ... in `dir`: (width, height, RGB bytes) each.
fn read_frames(dir: &Path) -> Vec<(u32, u32, Vec<u8>)> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|entry| entry.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    for (i, name) in names.iter().enumerate() {
        assert_eq!(name, &format!("frame_{i:06}.png"), "frames are numbered");
    }
    names
        .iter()
        .map(|name| {
            let file = std::fs::File::open(dir.join(name)).unwrap();
            let mut reader = png::Decoder::new(std::io::BufReader::new(file))
                .read_info()
                .unwrap();
            let mut pixels = vec![0; reader.output_buffer_size()];
            let info = reader.next_frame(&mut pixels).unwrap();
            assert_eq!(info.color_type, png::ColorType::Rgb, "{name}");
            pixels.truncate(info.buffer_size());
            (info.width, info.height, pixels)
        })
        .collect()
}

/// Share of pixels whose colour differs by more than a small tolerance.
fn changed_share(a: &[u8], b: &[u8]) -> f64 {
    let changed = a
        .chunks_exact(3)
        .zip(b.chunks_exact(3))
        .filter(|(p, q)| p.iter().zip(q.iter()).any(|(x, y)| x.abs_diff(*y) > 8))
        .count();
    changed as f64 / (a.len() / 3) as f64
}

/// Number of distinct colours in a frame.
fn colours(rgb: &[u8]) -> usize {
    let mut seen: Vec<[u8; 3]> = rgb.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect();
    seen.sort_unstable();
    seen.dedup();
    seen.len()
}

#[test]
fn a_trajectory_renders_frames_that_show_the_body_and_follow_its_motion() {
    let dir = tempfile::tempdir().unwrap();
    let steps = 60;
    let (init, actions) = hopper_trajectory(dir.path(), steps);
    let frames_dir = dir.path().join("frames");
    let run = render_trajectory(&init, &actions, &["--frames", s(&frames_dir)]);
    assert!(
        run.stdout.contains("return") && run.stdout.contains(&format!("over {steps} steps")),
        "{}",
        run.stdout
    );
    let frames = read_frames(&frames_dir);
    assert_eq!(
        frames.len(),
        steps + 1,
        "the initial state and one frame per step"
    );
    for (i, (w, h, rgb)) in frames.iter().enumerate() {
        assert_eq!((*w, *h), (WIDTH, HEIGHT), "frame {i}");
        // Not blank: a rendered scene (sky, floor, body, shading) has many colours, a cleared buffer one.
        assert!(
            colours(rgb) > 50,
            "frame {i} has only {} colours",
            colours(rgb)
        );
    }
    // The hopper moves (it is pushed by the actions and falls), so the picture changes over the trajectory...
    let (first, last) = (&frames[0].2, &frames[steps].2);
    let share = changed_share(first, last);
    assert!(
        share > 0.02,
        "only {:.1}% of pixels changed from the first frame to the last",
        share * 100.0
    );
    // ... and from step to step, not only once.
    let moving = frames
        .windows(2)
        .filter(|pair| changed_share(&pair[0].2, &pair[1].2) > 0.0)
        .count();
    assert!(
        moving > steps / 2,
        "only {moving} of {steps} steps changed the picture"
    );

    // A fixed camera of the model sees a different picture of the same state.
    let fixed_dir = dir.path().join("fixed");
    render_trajectory(
        &init,
        &actions,
        &["--frames", s(&fixed_dir), "--camera", "track"],
    );
    let fixed = read_frames(&fixed_dir);
    assert_eq!(fixed.len(), steps + 1);
    assert!(
        changed_share(&fixed[0].2, first) > 0.02,
        "--camera track changed nothing"
    );
}

#[test]
fn the_same_trajectory_renders_the_same_pixels_twice() {
    let dir = tempfile::tempdir().unwrap();
    let (init, actions) = hopper_trajectory(dir.path(), 15);
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    render_trajectory(&init, &actions, &["--frames", s(&a)]);
    render_trajectory(&init, &actions, &["--frames", s(&b)]);
    let (a, b) = (read_frames(&a), read_frames(&b));
    assert_eq!(a.len(), 16);
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert!(
            x == y,
            "frame {i} differs between two renders of the same input"
        );
    }
}

/// Frames of the first video stream, decoded and counted by ffprobe.
fn ffprobe_frames(path: &Path) -> usize {
    let output = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_frames"])
        .args([
            "-show_entries",
            "stream=nb_read_frames,width,height",
            "-of",
            "csv=p=0",
        ])
        .arg(path)
        .output()
        .expect("ffprobe runs (scripts/install-deps.sh installs ffmpeg)");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text = String::from_utf8(output.stdout).unwrap();
    let fields: Vec<&str> = text.trim().split(',').collect();
    assert_eq!(fields.len(), 3, "{text}");
    assert_eq!(
        (fields[0], fields[1]),
        (&*WIDTH.to_string(), &*HEIGHT.to_string()),
        "video size"
    );
    fields[2].parse().unwrap()
}

#[test]
fn an_mp4_has_one_frame_per_state_and_a_gif_follows_real_time() {
    let dir = tempfile::tempdir().unwrap();
    let steps = 29;
    let (init, actions) = hopper_trajectory(dir.path(), steps);
    let mp4 = dir.path().join("hopper.mp4");
    let run = render_trajectory(&init, &actions, &["--out", s(&mp4)]);
    assert!(
        run.stdout.contains(&format!("wrote {} frames", steps + 1)),
        "{}",
        run.stdout
    );
    assert_eq!(ffprobe_frames(&mp4), steps + 1);

    // --seconds keeps the first frames only: 0.1 s of hopper's 0.008 s steps is the initial state and 12 steps.
    let short = dir.path().join("short.mp4");
    render_trajectory(&init, &actions, &["--out", s(&short), "--seconds", "0.1"]);
    assert_eq!(ffprobe_frames(&short), 13);
    // --fps 25 draws every fifth of hopper's 125 states a second (states 0, 5, ..., 25), in real time.
    let slow = dir.path().join("slow.mp4");
    render_trajectory(&init, &actions, &["--out", s(&slow), "--fps", "25"]);
    assert_eq!(ffprobe_frames(&slow), 6);

    // Hopper's control rate is 125 frames a second; a GIF keeps every third frame (41.7 a second, above GIF's
    // 50-a-second limit otherwise), with delays that add up to the trajectory's real duration.
    let gif_path = dir.path().join("hopper.gif");
    render_trajectory(&init, &actions, &["--out", s(&gif_path)]);
    let mut decoder = gif::DecodeOptions::new()
        .read_info(std::fs::File::open(&gif_path).unwrap())
        .unwrap();
    assert_eq!(
        (decoder.width() as u32, decoder.height() as u32),
        (WIDTH, HEIGHT)
    );
    let (mut frames, mut centiseconds) = (0, 0u32);
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        frames += 1;
        centiseconds += u32::from(frame.delay);
        assert!(frame.delay >= 2, "frame {frames} delay {}", frame.delay);
    }
    assert_eq!(frames, (steps + 1).div_ceil(3));
    assert_eq!(centiseconds, 24, "30 states of 8 ms");

    // --colors 16: every frame's palette has at most 16 colours, and the file is smaller.
    let small = dir.path().join("small.gif");
    render_trajectory(&init, &actions, &["--out", s(&small), "--colors", "16"]);
    let mut decoder = gif::DecodeOptions::new()
        .read_info(std::fs::File::open(&small).unwrap())
        .unwrap();
    let mut small_frames = 0;
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        small_frames += 1;
        let palette = frame.palette.as_ref().expect("a local palette per frame");
        assert!(palette.len() <= 16 * 3, "{} colours", palette.len() / 3);
    }
    assert_eq!(small_frames, frames);
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    assert!(
        size(&small) < size(&gif_path),
        "{} vs {}",
        size(&small),
        size(&gif_path)
    );
}

#[test]
fn a_plain_frame_has_fewer_colours_and_still_shows_the_body() {
    let dir = tempfile::tempdir().unwrap();
    let (init, actions) = hopper_trajectory(dir.path(), 2);
    let (full, plain) = (dir.path().join("full"), dir.path().join("plain"));
    render_trajectory(&init, &actions, &["--frames", s(&full)]);
    render_trajectory(&init, &actions, &["--frames", s(&plain), "--plain"]);
    let (full, plain) = (read_frames(&full), read_frames(&plain));
    assert_eq!(full.len(), plain.len());
    let (f, p) = (colours(&full[0].2), colours(&plain[0].2));
    assert!(p < f, "plain {p} colours, full {f}");
    // The top tenth is mostly sky: a skybox's shades in the full frame, a flat background when plain.
    let sky = |frame: &(u32, u32, Vec<u8>)| {
        colours(&frame.2[..(frame.1 as usize / 10) * frame.0 as usize * 3])
    };
    let (full_sky, plain_sky) = (sky(&full[0]), sky(&plain[0]));
    assert!(
        plain_sky < full_sky,
        "sky colours: plain {plain_sky}, full {full_sky}"
    );
    assert!(changed_share(&full[0].2, &plain[0].2) > 0.05);
}

#[test]
fn bad_input_gets_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let (init, actions) = hopper_trajectory(dir.path(), 3);
    let frames = dir.path().join("frames");
    let trajectory = |extra: &[&str]| {
        let mut args = vec![
            "render",
            "--env",
            "hopper",
            "--init",
            s(&init),
            "--actions",
            s(&actions),
        ];
        args.extend(extra);
        cli_fails(&args).stderr
    };

    let error = trajectory(&["--frames", s(&frames), "--camera", "nope"]);
    assert!(
        error.contains("no camera named \"nope\"") && error.contains("track"),
        "names the camera and the model's cameras: {error}"
    );
    let error = trajectory(&["--frames", s(&frames), "--width", "0"]);
    assert!(error.contains("frame size 0×480 is invalid"), "{error}");
    let error = trajectory(&["--frames", s(&frames), "--height", "5000"]);
    assert!(error.contains("between 1 and 4096"), "{error}");
    let unwritable = dir.path().join("no-such-dir").join("out.gif");
    let error = trajectory(&["--out", s(&unwritable)]);
    assert!(
        error.contains(&format!("cannot write {}", unwritable.display())),
        "{error}"
    );
    let error = trajectory(&["--out", s(&dir.path().join("out.gif")), "--colors", "1"]);
    assert!(
        error.contains("--colors must be between 2 and 256, not 1"),
        "{error}"
    );
    let error = trajectory(&["--out", s(&dir.path().join("out.mp4")), "--colors", "16"]);
    assert!(error.contains("needs --out FILE.gif"), "{error}");
    let error = trajectory(&["--out", s(&dir.path().join("out.avi"))]);
    assert!(error.contains("must end in .mp4 or .gif"), "{error}");
    let error = trajectory(&["--frames", s(&frames), "--fps", "0"]);
    assert!(error.contains("--fps must be a positive number"), "{error}");
    let error = trajectory(&["--frames", s(&frames), "--fps", "200"]);
    assert!(
        error.contains("above hopper's control rate of 125"),
        "{error}"
    );
    let error = cli_fails(&[
        "render",
        "--init",
        s(&init),
        "--actions",
        s(&actions),
        "--frames",
        s(&frames),
    ])
    .stderr;
    assert!(error.contains("needs --env NAME"), "{error}");

    // A run that has not saved a checkpoint yet.
    let run = dir.path().join("run");
    std::fs::create_dir_all(run.join("checkpoints")).unwrap();
    std::fs::copy(repo_path("configs/default.json"), run.join("config.json")).unwrap();
    let error = cli_fails(&["render", "--run", s(&run), "--frames", s(&frames)]).stderr;
    assert!(error.contains("has no checkpoint to render"), "{error}");
    let error = cli_fails(&[
        "render",
        "--run",
        s(&run),
        "--checkpoint",
        s(&run.join("checkpoints/nope.ckpt")),
        "--frames",
        s(&frames),
    ])
    .stderr;
    assert!(error.contains("does not exist"), "{error}");
}

/// `(episode, return, length)` of the `episode N return R length L` lines `eval` and `render` print.
fn episode_lines(stdout: &str) -> Vec<(String, String, String)> {
    stdout
        .lines()
        .filter_map(|line| {
            let words: Vec<&str> = line.split_whitespace().collect();
            match words[..] {
                ["episode", n, "return", r, "length", l] => {
                    Some((n.to_string(), r.to_string(), l.to_string()))
                }
                _ => None,
            }
        })
        .collect()
}

#[test]
fn a_trained_runs_episodes_render_with_evals_returns() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let config = repo_path("configs/mlp/hopper.json");
    let mut args = vec!["train", "--config", s(&config), "--out", s(&run)];
    args.extend(TINY_TRAINING);
    cli_ok(&args);

    let eval = cli_ok(&[
        "eval",
        "--run",
        s(&run),
        "--episodes",
        "2",
        "--deterministic",
    ]);
    let frames = dir.path().join("frames");
    let render = cli_ok(&[
        "render",
        "--run",
        s(&run),
        "--episodes",
        "2",
        "--frames",
        s(&frames),
        "--width",
        "64",
        "--height",
        "48",
    ]);
    let (want, got) = (episode_lines(&eval.stdout), episode_lines(&render.stdout));
    assert_eq!(want.len(), 2, "{}", eval.stdout);
    assert_eq!(
        got, want,
        "render's episodes are eval's:\n{}\n{}",
        render.stdout, eval.stdout
    );
    // One frame for each episode's initial state and one per step, the final state included.
    let lengths: usize = want
        .iter()
        .map(|(_, _, l)| l.parse::<usize>().unwrap() + 1)
        .sum();
    assert_eq!(read_frames(&frames).len(), lengths);

    // An explicit checkpoint of the run gives the same episodes; one of another config is refused.
    let latest = run.join("checkpoints").join("latest.ckpt");
    let again = cli_ok(&[
        "render",
        "--run",
        s(&run),
        "--checkpoint",
        s(&latest),
        "--episodes",
        "2",
        "--frames",
        s(&dir.path().join("again")),
        "--width",
        "32",
        "--height",
        "24",
    ]);
    assert_eq!(episode_lines(&again.stdout), want);
    let other = dir.path().join("other");
    let config = repo_path("configs/mlp/walker2d.json");
    let mut args = vec!["train", "--config", s(&config), "--out", s(&other)];
    args.extend(TINY_TRAINING);
    cli_ok(&args);
    let other_checkpoint = std::fs::read_dir(other.join("checkpoints"))
        .unwrap()
        .map(|entry| entry.unwrap().path())
        .find(|path| path.is_file())
        .expect("the other run saved a checkpoint");
    let error = cli_fails(&[
        "render",
        "--run",
        s(&run),
        "--checkpoint",
        s(&other_checkpoint),
        "--frames",
        s(&dir.path().join("x")),
    ])
    .stderr;
    assert!(
        error.contains("was not written by the config of"),
        "{error}"
    );
}

#[test]
fn a_graph_policy_renders_zero_shot_on_a_larger_centipede_as_eval_scores_it() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("four");
    common::train_config(
        "configs/nervenet/centipede_four.json",
        &run,
        &TINY_TRAINING,
        &[],
    );
    let episodes = |command: &str, extra: &[&str]| {
        let mut args = vec![
            command,
            "--run",
            s(&run),
            "--env",
            "centipede_six",
            "--episodes",
            "1",
        ];
        args.extend(extra);
        episode_lines(&cli_ok(&args).stdout)
    };
    let want = episodes("eval", &["--deterministic"]);
    let frames = dir.path().join("six");
    let got = episodes(
        "render",
        &[
            "--frames",
            s(&frames),
            "--width",
            "64",
            "--height",
            "48",
            "--plain",
        ],
    );
    assert_eq!(want.len(), 1);
    assert_eq!(got, want, "the zero-shot episode is eval's");
    let length: usize = want[0].2.parse().unwrap();
    let frames = read_frames(&frames);
    assert_eq!(frames.len(), length + 1);
    // The six-legged body is drawn: the first frame is not one flat colour.
    assert!(colours(&frames[0].2) > 2, "the body shows in the frame");
}
