//! Finds MuJoCo 2.2.2, checks its version and generates the bindings.
//!
//! Search order: `MUJOCO_INCLUDE_DIR` / `MUJOCO_LIB_DIR`, then Debian's default paths. The library directory may
//! hold only the versioned `libmujoco.so.2.2.2` (as the PyPI wheel's does): we then link that file through a
//! symlink in `OUT_DIR`, so the AVX build of the same version can be used.

use std::env;
use std::fs;
use std::path::{Path, PathBuf};

const REQUIRED_VERSION: u32 = 222;
/// The visualisation and rendering functions bound (bindgen anchors each name): offscreen rendering of a scene.
const RENDER_FUNCTIONS: [&str; 13] = [
    "mjv_defaultCamera",
    "mjv_defaultOption",
    "mjv_defaultPerturb",
    "mjv_defaultScene",
    "mjv_makeScene",
    "mjv_updateScene",
    "mjv_freeScene",
    "mjr_defaultContext",
    "mjr_makeContext",
    "mjr_setBuffer",
    "mjr_render",
    "mjr_readPixels",
    "mjr_freeContext",
];
const SONAME: &str = "libmujoco.so.2.2.2";
const HELP: &str = "install it with `apt-get install libmujoco-dev libclang-dev`, or point MUJOCO_INCLUDE_DIR \
                    (the folder holding mujoco/mujoco.h) and MUJOCO_LIB_DIR (the folder holding libmujoco.so) at \
                    another MuJoCo 2.2.2";

fn fail(message: String) -> ! {
    eprintln!("error: {message}");
    panic!("mujoco-sys: {message}");
}

fn multiarch_dirs() -> Vec<PathBuf> {
    let arch = env::var("CARGO_CFG_TARGET_ARCH").unwrap_or_default();
    let triple = match arch.as_str() {
        "x86_64" => "x86_64-linux-gnu",
        "aarch64" => "aarch64-linux-gnu",
        other => other,
    };
    vec![
        PathBuf::from(format!("/usr/lib/{triple}")),
        PathBuf::from("/usr/lib"),
        PathBuf::from("/usr/local/lib"),
    ]
}

fn include_dir() -> PathBuf {
    if let Some(dir) = env::var_os("MUJOCO_INCLUDE_DIR") {
        let dir = PathBuf::from(dir);
        if !dir.join("mujoco/mujoco.h").is_file() {
            fail(format!(
                "MUJOCO_INCLUDE_DIR={} has no mujoco/mujoco.h; {HELP}",
                dir.display()
            ));
        }
        return dir;
    }
    for dir in ["/usr/include", "/usr/local/include"] {
        if Path::new(dir).join("mujoco/mujoco.h").is_file() {
            return PathBuf::from(dir);
        }
    }
    fail(format!(
        "MuJoCo headers (mujoco/mujoco.h) not found; {HELP}"
    ));
}

/// The directory to link from and whether it holds an unversioned `libmujoco.so`.
fn lib_dir() -> (PathBuf, bool) {
    let has = |dir: &Path, name: &str| dir.join(name).exists();
    if let Some(dir) = env::var_os("MUJOCO_LIB_DIR") {
        let dir = PathBuf::from(dir);
        if has(&dir, "libmujoco.so") {
            return (dir, true);
        }
        if has(&dir, SONAME) {
            return (dir, false);
        }
        fail(format!(
            "MUJOCO_LIB_DIR={} holds neither libmujoco.so nor {SONAME}; {HELP}",
            dir.display()
        ));
    }
    for dir in multiarch_dirs() {
        if has(&dir, "libmujoco.so") {
            return (dir, true);
        }
    }
    fail(format!("libmujoco.so not found; {HELP}"));
}

fn header_version(include: &Path) -> u32 {
    let header = include.join("mujoco/mujoco.h");
    let text = fs::read_to_string(&header)
        .unwrap_or_else(|e| fail(format!("cannot read {}: {e}", header.display())));
    text.lines()
        .find_map(|line| {
            let rest = line.trim().strip_prefix("#define mjVERSION_HEADER")?;
            rest.trim().parse().ok()
        })
        .unwrap_or_else(|| fail(format!("{} defines no mjVERSION_HEADER", header.display())))
}

fn main() {
    println!("cargo:rerun-if-env-changed=MUJOCO_INCLUDE_DIR");
    println!("cargo:rerun-if-env-changed=MUJOCO_LIB_DIR");
    println!("cargo:rerun-if-changed=wrapper.h");
    println!("cargo:rerun-if-changed=build.rs");

    let include = include_dir();
    let version = header_version(&include);
    if version != REQUIRED_VERSION {
        fail(format!(
            "{} has mjVERSION_HEADER {version}, this crate binds MuJoCo {REQUIRED_VERSION} (2.2.2) only; {HELP}",
            include.join("mujoco/mujoco.h").display()
        ));
    }

    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    let (lib, unversioned) = lib_dir();
    let link_dir = if unversioned {
        lib.clone()
    } else {
        // Only the versioned file exists: give the linker a `libmujoco.so` that points at it.
        let shim = out.join("lib");
        fs::create_dir_all(&shim)
            .unwrap_or_else(|e| fail(format!("cannot create {}: {e}", shim.display())));
        let link = shim.join("libmujoco.so");
        let _ = fs::remove_file(&link);
        std::os::unix::fs::symlink(lib.join(SONAME), &link)
            .unwrap_or_else(|e| fail(format!("cannot link {}: {e}", link.display())));
        shim
    };
    println!("cargo:rustc-link-search=native={}", link_dir.display());
    println!("cargo:rustc-link-lib=dylib=mujoco");
    // Metadata for dependents (DEP_MUJOCO_*): the root build script embeds it and sets the run-time path.
    println!("cargo:lib_dir={}", lib.display());
    println!("cargo:include_dir={}", include.display());
    println!("cargo:version={version}");

    let bindings = bindgen::Builder::default()
        .header("wrapper.h")
        .clang_arg(format!("-I{}", include.display()))
        // The simulation API, and of visualisation (mjv_) and rendering (mjr_) only the offscreen subset that
        // `coordigraph render` uses; no UI (mjui_) functions. libmujoco loads OpenGL itself at run time (from the
        // context the caller made current), so binding mjr_ functions adds no link-time GL dependency.
        .allowlist_function("mj_.*")
        .allowlist_function("mju_.*")
        .allowlist_function(RENDER_FUNCTIONS.join("|"))
        .allowlist_type("mj.*")
        .allowlist_var("mj.*")
        .allowlist_var("mju_.*")
        .blocklist_function("mjui_.*")
        .default_enum_style(bindgen::EnumVariation::Consts)
        .derive_default(false)
        .layout_tests(true)
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()))
        .generate()
        .unwrap_or_else(|e| fail(format!("bindgen failed on {}: {e}", include.display())));
    bindings
        .write_to_file(out.join("bindings.rs"))
        .unwrap_or_else(|e| fail(format!("cannot write bindings: {e}")));
}
