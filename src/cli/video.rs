//! Where rendered frames go: an MP4 encoded by an `ffmpeg` subprocess fed raw RGB frames on its stdin, an animated
//! GIF (the `gif` crate), or numbered PNG files (the `png` crate).

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::thread::JoinHandle;

use anyhow::{bail, Context};

const FFMPEG_HINT: &str = "MP4 output needs ffmpeg: install it with `apt-get install ffmpeg` \
                           (scripts/install-deps.sh does), or write a GIF or --frames DIR instead";
/// Shortest frame delay that every GIF viewer honours (browsers slow shorter delays down to 1/10 s).
const GIF_MIN_DELAY_CS: f64 = 2.0;
/// NeuQuant sampling factor for GIF palettes: 1 is the best quality, 30 the fastest; 10 is the usual trade-off.
const GIF_QUANTIZER_SPEED: i32 = 10;

/// The destination chosen on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) enum Output {
    Mp4(PathBuf),
    /// The file and its palette size per frame.
    Gif(PathBuf, usize),
    Frames(PathBuf),
}

impl Output {
    /// `--out FILE.mp4|FILE.gif` or `--frames DIR`.
    /// `colors`: the GIF palette size (`--colors`), 2 to 256; only for a GIF.
    pub fn from_args(
        out: Option<&Path>,
        frames: Option<&Path>,
        colors: Option<usize>,
    ) -> anyhow::Result<Output> {
        let output = Self::from_paths(out, frames)?;
        match (colors, &output) {
            (None, _) => Ok(output),
            (Some(n), Output::Gif(path, _)) => {
                if !(2..=256).contains(&n) {
                    bail!("--colors must be between 2 and 256, not {n}");
                }
                Ok(Output::Gif(path.clone(), n))
            }
            (Some(_), _) => bail!("--colors sets a GIF's palette size; it needs --out FILE.gif"),
        }
    }

    fn from_paths(out: Option<&Path>, frames: Option<&Path>) -> anyhow::Result<Output> {
        match (out, frames) {
            (Some(path), None) => {
                let extension = path
                    .extension()
                    .and_then(|e| e.to_str())
                    .map(str::to_ascii_lowercase);
                match extension.as_deref() {
                    Some("mp4") => Ok(Output::Mp4(path.to_path_buf())),
                    Some("gif") => Ok(Output::Gif(path.to_path_buf(), 256)),
                    _ => bail!(
                        "--out {}: the file name must end in .mp4 or .gif (or write PNG frames with --frames DIR)",
                        path.display()
                    ),
                }
            }
            (None, Some(dir)) => Ok(Output::Frames(dir.to_path_buf())),
            _ => bail!("give exactly one of --out FILE.mp4|FILE.gif and --frames DIR"),
        }
    }

    /// Checks, before anything is rendered, that the destination can be written (and that ffmpeg runs, for MP4).
    pub fn prepare(&self) -> anyhow::Result<()> {
        match self {
            Output::Mp4(path) => {
                let ran = Command::new("ffmpeg")
                    .arg("-version")
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .status();
                match ran {
                    Ok(status) if status.success() => {}
                    Ok(status) => bail!("`ffmpeg -version` failed ({status}); {FFMPEG_HINT}"),
                    Err(error) => bail!("cannot run ffmpeg ({error}); {FFMPEG_HINT}"),
                }
                create_file(path).map(drop)
            }
            Output::Gif(path, _) => create_file(path).map(drop),
            Output::Frames(dir) => {
                std::fs::create_dir_all(dir).with_context(|| {
                    format!("cannot create the frames directory {}", dir.display())
                })?;
                let probe = dir.join(".coordigraph-write-test");
                create_file(&probe)?;
                let _ = std::fs::remove_file(&probe);
                Ok(())
            }
        }
    }

    /// Starts writing `width × height` frames shown at `fps` frames per second.
    pub fn open(&self, width: u32, height: u32, fps: f64) -> anyhow::Result<Box<dyn FrameSink>> {
        Ok(match self {
            Output::Mp4(path) => Box::new(Mp4::start(path, width, height, fps)?),
            Output::Gif(path, colors) => Box::new(Gif::create(path, width, height, fps, *colors)?),
            Output::Frames(dir) => Box::new(PngFrames {
                dir: dir.clone(),
                width,
                height,
                written: 0,
            }),
        })
    }

    /// Removes a partly written video after a failure (frames already written stay).
    pub fn discard(&self) {
        if let Output::Mp4(path) | Output::Gif(path, _) = self {
            let _ = std::fs::remove_file(path);
        }
    }

    pub fn path(&self) -> &Path {
        match self {
            Output::Mp4(path) | Output::Gif(path, _) | Output::Frames(path) => path,
        }
    }
}

fn create_file(path: &Path) -> anyhow::Result<File> {
    File::create(path).with_context(|| format!("cannot write {}", path.display()))
}

/// A stream of RGB frames (`width × height × 3` bytes, top row first).
pub(super) trait FrameSink {
    fn push(&mut self, rgb: &[u8]) -> anyhow::Result<()>;
    /// Completes the output; returns the number of frames it holds.
    fn finish(self: Box<Self>) -> anyhow::Result<usize>;
}

/// H.264 in MP4 by `ffmpeg`, which reads raw frames from a pipe.
struct Mp4 {
    path: PathBuf,
    child: Child,
    stdin: Option<ChildStdin>,
    /// ffmpeg's stderr, read on a thread so that a chatty ffmpeg never blocks on a full pipe.
    stderr: Option<JoinHandle<String>>,
    frames: usize,
}

impl Mp4 {
    fn start(path: &Path, width: u32, height: u32, fps: f64) -> anyhow::Result<Mp4> {
        let mut child = Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-y"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-video_size", &format!("{width}x{height}")])
            .args(["-framerate", &format!("{fps}")])
            .args(["-i", "-"])
            // yuv420p (what every player decodes) needs even sides: pad odd ones by a pixel.
            .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
            .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "20"])
            .args(["-movflags", "+faststart"])
            .arg(path)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start ffmpeg; {FFMPEG_HINT}"))?;
        let stdin = child.stdin.take();
        let stderr = child.stderr.take().map(|mut pipe| {
            std::thread::spawn(move || {
                let mut text = String::new();
                let _ = pipe.read_to_string(&mut text);
                text
            })
        });
        Ok(Mp4 {
            path: path.to_path_buf(),
            child,
            stdin,
            stderr,
            frames: 0,
        })
    }

    /// Waits for ffmpeg and turns a failure into an error with its own message.
    fn wait(&mut self) -> anyhow::Result<()> {
        drop(self.stdin.take());
        let status = self.child.wait().context("ffmpeg did not exit")?;
        let message = self
            .stderr
            .take()
            .and_then(|reader| reader.join().ok())
            .unwrap_or_default();
        if !status.success() {
            bail!(
                "ffmpeg could not write {} ({status}): {}",
                self.path.display(),
                message.trim()
            );
        }
        Ok(())
    }
}

impl FrameSink for Mp4 {
    fn push(&mut self, rgb: &[u8]) -> anyhow::Result<()> {
        let stdin = self
            .stdin
            .as_mut()
            .expect("frames are pushed before finish");
        if stdin.write_all(rgb).is_err() {
            // ffmpeg stopped reading: its exit status and message say why.
            self.wait()?;
            bail!("ffmpeg stopped reading frames");
        }
        self.frames += 1;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> anyhow::Result<usize> {
        self.wait()?;
        Ok(self.frames)
    }
}

impl Drop for Mp4 {
    fn drop(&mut self) {
        // After an error elsewhere: close the pipe so that ffmpeg exits, and reap it.
        if self.stdin.take().is_some() {
            let _ = self.child.wait();
        }
    }
}

/// An animated GIF that loops, each frame with its own palette (256 colours unless `--colors` says fewer).
///
/// GIF delays are whole hundredths of a second, and viewers slow delays under 2/100 s down. So at a higher frame
/// rate every `stride`-th frame is kept, and each kept frame's delay is chosen so that the total shown time
/// follows the real time of the frames (delays alternate, e.g. 2 and 3 hundredths for 40 frames a second).
struct Gif {
    encoder: gif::Encoder<BufWriter<File>>,
    path: PathBuf,
    width: u16,
    height: u16,
    stride: usize,
    /// Seconds per pushed frame.
    period: f64,
    /// Palette size of each frame.
    colors: usize,
    pushed: usize,
    written: usize,
    /// Hundredths of a second covered by the frames written so far.
    shown_cs: u64,
    /// The frame waiting for its delay (known once the next kept frame, or the end, arrives).
    pending: Option<gif::Frame<'static>>,
}

impl Gif {
    fn create(
        path: &Path,
        width: u32,
        height: u32,
        fps: f64,
        colors: usize,
    ) -> anyhow::Result<Gif> {
        let file = create_file(path)?;
        let (w, h) = (to_u16(width)?, to_u16(height)?);
        let mut encoder = gif::Encoder::new(BufWriter::new(file), w, h, &[])
            .with_context(|| format!("cannot write {}", path.display()))?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let period = 1.0 / fps;
        let stride = ((GIF_MIN_DELAY_CS / 100.0) / period).ceil().max(1.0) as usize;
        Ok(Gif {
            encoder,
            path: path.to_path_buf(),
            width: w,
            height: h,
            stride,
            period,
            colors,
            pushed: 0,
            written: 0,
            shown_cs: 0,
            pending: None,
        })
    }

    /// Writes the pending frame, shown until `until_frame` (a pushed-frame count).
    fn flush_pending(&mut self, until_frame: usize) -> anyhow::Result<()> {
        if let Some(mut frame) = self.pending.take() {
            let end_cs = (until_frame as f64 * self.period * 100.0).round() as u64;
            let delay = end_cs
                .saturating_sub(self.shown_cs)
                .max(GIF_MIN_DELAY_CS as u64);
            self.shown_cs += delay;
            frame.delay = delay.min(u16::MAX as u64) as u16;
            self.encoder
                .write_frame(&frame)
                .with_context(|| format!("cannot write {}", self.path.display()))?;
            self.written += 1;
        }
        Ok(())
    }
}

fn to_u16(side: u32) -> anyhow::Result<u16> {
    u16::try_from(side)
        .map_err(|_| anyhow::anyhow!("a GIF frame side is at most 65535 pixels, not {side}"))
}

impl FrameSink for Gif {
    fn push(&mut self, rgb: &[u8]) -> anyhow::Result<()> {
        if self.pushed % self.stride == 0 {
            self.flush_pending(self.pushed)?;
            self.pending = Some(if self.colors == 256 {
                gif::Frame::from_rgb_speed(self.width, self.height, rgb, GIF_QUANTIZER_SPEED)
            } else {
                // A smaller palette: shorter LZW codes, and smooth shading collapses into flat areas.
                let rgba: Vec<u8> = rgb
                    .chunks_exact(3)
                    .flat_map(|p| [p[0], p[1], p[2], 255])
                    .collect();
                let quant = color_quant::NeuQuant::new(GIF_QUANTIZER_SPEED, self.colors, &rgba);
                let indices: Vec<u8> = rgba
                    .chunks_exact(4)
                    .map(|p| quant.index_of(p) as u8)
                    .collect();
                gif::Frame::from_palette_pixels(
                    self.width,
                    self.height,
                    indices,
                    quant.color_map_rgb(),
                    None,
                )
            });
        }
        self.pushed += 1;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> anyhow::Result<usize> {
        let pushed = self.pushed;
        self.flush_pending(pushed)?;
        let written = self.written;
        let mut file = self
            .encoder
            .into_inner()
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        file.flush()
            .with_context(|| format!("cannot write {}", self.path.display()))?;
        Ok(written)
    }
}

/// `frame_000000.png`, `frame_000001.png`, ... in a directory.
struct PngFrames {
    dir: PathBuf,
    width: u32,
    height: u32,
    written: usize,
}

/// The file name of PNG frame `index`.
pub(super) fn frame_file_name(index: usize) -> String {
    format!("frame_{index:06}.png")
}

impl FrameSink for PngFrames {
    fn push(&mut self, rgb: &[u8]) -> anyhow::Result<()> {
        let path = self.dir.join(frame_file_name(self.written));
        let file = create_file(&path)?;
        let mut encoder = png::Encoder::new(BufWriter::new(file), self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder
            .write_header()
            .with_context(|| format!("cannot write {}", path.display()))?;
        writer
            .write_image_data(rgb)
            .and_then(|()| writer.finish())
            .with_context(|| format!("cannot write {}", path.display()))?;
        self.written += 1;
        Ok(())
    }

    fn finish(self: Box<Self>) -> anyhow::Result<usize> {
        Ok(self.written)
    }
}
