//! Records the git commit the binary is built from as `SOFTCTL_GIT_COMMIT` (12 hex digits,
//! `-dirty` when tracked files differ from it at build time), for the version line of `softctl reproduce`'s
//! report. Outside a git checkout (a source tarball, a vendored crate) or without `git`,
//! nothing is set and the report says so.

use std::path::Path;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let manifest = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".into());
    let dir = Path::new(&manifest);
    // only this workspace's own checkout counts: a source tarball unpacked inside some
    // other repository must not report that repository's commit
    let ours = dir.join("../..").canonicalize().ok();
    let top = git(&["-C", &manifest, "rev-parse", "--show-toplevel"])
        .and_then(|t| Path::new(&t).canonicalize().ok());
    let commit = git(&["-C", &manifest, "rev-parse", "--short=12", "HEAD"]);
    let Some(commit) = commit.filter(|_| top.is_some() && top == ours) else {
        println!("cargo:rerun-if-changed=build.rs");
        return;
    };
    // rerun when HEAD moves (checkout, commit); the sources themselves are watched so that
    // an edit marks the build dirty. Not the index: `git status` may rewrite it, and it
    // says nothing about what the binary is built from.
    if let Some(path) = git(&["-C", &manifest, "rev-parse", "--git-path", "HEAD"]) {
        let path = if Path::new(&path).is_absolute() {
            path
        } else {
            dir.join(path).display().to_string()
        };
        println!("cargo:rerun-if-changed={path}");
    }
    let branch = git(&["-C", &manifest, "symbolic-ref", "-q", "HEAD"]);
    if let Some(path) = branch.and_then(|r| git(&["-C", &manifest, "rev-parse", "--git-path", &r]))
    {
        let path = if Path::new(&path).is_absolute() {
            path
        } else {
            dir.join(path).display().to_string()
        };
        println!("cargo:rerun-if-changed={path}");
    }
    // the sources of the workspace's crates (a directory is scanned recursively); edits
    // elsewhere (docs, tests) do not change what the binary runs and do not rebuild it
    for krate in ["core", "sim", "hw", "cli"] {
        println!(
            "cargo:rerun-if-changed={}",
            dir.join("..").join(krate).join("src").display()
        );
    }
    // --no-optional-locks: status must not refresh the index behind cargo's back
    let dirty = git(&[
        "--no-optional-locks",
        "-C",
        &manifest,
        "status",
        "--porcelain",
        "--untracked-files=no",
    ])
    .is_some_and(|s| !s.is_empty());
    println!(
        "cargo:rustc-env=SOFTCTL_GIT_COMMIT={commit}{}",
        if dirty { "-dirty" } else { "" }
    );
}
