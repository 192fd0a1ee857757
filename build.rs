//! Embeds the git commit and the MuJoCo build facts, and points the run-time library path at the MuJoCo that
//! `mujoco-sys` linked (so a `MUJOCO_LIB_DIR` outside the loader's default path, such as the AVX build, is found).

use std::process::Command;

fn main() {
    let commit = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|out| out.status.success())
        .map(|out| String::from_utf8_lossy(&out.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=COORDIGRAPH_GIT_COMMIT={commit}");
    // Asked of git, as in a `git worktree` checkout `.git` is a file and these live elsewhere: a path that does
    // not exist would make cargo rerun this script, and so rebuild the crate, on every build.
    for file in ["HEAD", "index"] {
        let path = Command::new("git")
            .args(["rev-parse", "--git-path", file])
            .output()
            .ok()
            .filter(|out| out.status.success())
            .map(|out| String::from_utf8_lossy(&out.stdout).trim().to_string())
            .unwrap_or_else(|| format!(".git/{file}"));
        println!("cargo:rerun-if-changed={path}");
    }

    let version = std::env::var("DEP_MUJOCO_VERSION").unwrap_or_else(|_| "unknown".into());
    let lib_dir = std::env::var("DEP_MUJOCO_LIB_DIR").unwrap_or_default();
    println!("cargo:rustc-env=COORDIGRAPH_MUJOCO_VERSION={version}");
    if !lib_dir.is_empty() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{lib_dir}");
    }
}
