//! Shared by the integration tests: the GPU renderer, the one list of tests allowed to skip, and the check of a
//! test that runs itself as a child process.
//!
//! **A test that cannot run fails.** When a test cannot do what it is for (no Vulkan adapter, or
//! `RIGCAL_SKIP_GPU_TESTS` set), it calls [`cannot_run`], which panics with the reason and the fix — unless the
//! test is listed by name in [`ALLOWED_SKIPS`] (`tests/allowed_skips.txt`, committed, the only place), in which
//! case it prints a `SKIPPED <binary>::<test> [<kind>]: <reason>` line to the real stderr (past libtest's output
//! capture, so it shows in every run) and the test returns. `.ci/run` fails on any skipped GPU test and prints
//! the list at the end.
#![allow(dead_code)]

use std::io::Write;
use std::path::PathBuf;
use std::process::Output;
use std::sync::OnceLock;

use rigcal::sensors::camera::Renderer;

/// The committed list of tests allowed to skip, relative to the repository root. One `binary::test` per line
/// (`camera::edges_are_sharp`), or `binary::*` for every test of a binary; `#` starts a comment.
pub const ALLOWED_SKIPS: &str = "tests/allowed_skips.txt";

/// This test binary's name (`camera`, `golden`, …): the first part of a name in [`ALLOWED_SKIPS`].
pub const BINARY: &str = env!("CARGO_CRATE_NAME");

/// `binary::test` of the running test (libtest names each test's thread after the test).
pub fn current_test() -> String {
    let thread = std::thread::current();
    format!("{BINARY}::{}", thread.name().unwrap_or("<unnamed thread>"))
}

/// Whether `test` (`binary::test`) is listed in the text of an allowed-skips file.
pub fn is_listed(list: &str, test: &str) -> bool {
    list.lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
        .any(|entry| match entry.strip_suffix('*') {
            Some(prefix) => prefix.ends_with("::") && test.starts_with(prefix),
            None => entry == test,
        })
}

/// Fails the running test because it cannot run (`kind`: `gpu`, …; `reason`: why, with the fix), unless it
/// is listed in [`ALLOWED_SKIPS`]: then it prints the `SKIPPED` line and returns, and the caller returns too.
pub fn cannot_run(kind: &str, reason: &str) {
    let test = current_test();
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(ALLOWED_SKIPS);
    let list = std::fs::read_to_string(&path).unwrap_or_default();
    if is_listed(&list, &test) {
        // Straight to the process's stderr: libtest captures `eprintln!` of a passing test.
        let _ = writeln!(
            std::io::stderr().lock(),
            "\nSKIPPED {test} [{kind}]: {reason} (allowed by {ALLOWED_SKIPS})"
        );
        return;
    }
    panic!(
        "{test} cannot run: {reason}\n\
         A test that cannot run fails. To let it skip on this machine, list `{test}` in {ALLOWED_SKIPS} \
         (CI fails on a skipped GPU test all the same)."
    );
}

/// The one renderer of a test binary (a device per run, as `generate` does). Without an adapter, or with
/// `RIGCAL_SKIP_GPU_TESTS` set (the adapter is then not even tried), the test fails with the install hint
/// unless [`ALLOWED_SKIPS`] lists it ([`cannot_run`]); `None` then means "skipped, return".
pub fn renderer() -> Option<&'static Renderer> {
    static R: OnceLock<Result<Renderer, String>> = OnceLock::new();
    let r = R.get_or_init(|| {
        if std::env::var_os("RIGCAL_SKIP_GPU_TESTS").is_some() {
            Err("RIGCAL_SKIP_GPU_TESTS is set, so the Vulkan adapter was not tried (unset it to run the \
                 GPU tests; lavapipe: apt-get install -y mesa-vulkan-drivers libvulkan1)"
                .into())
        } else {
            Renderer::new().map_err(|e| e.to_string())
        }
    });
    match r {
        Ok(r) => Some(r),
        Err(e) => {
            cannot_run("gpu", e);
            None
        }
    }
}

/// libtest's counts in a test binary's stdout: `(running, passed, failed)` from `running N tests` and
/// `test result: … N passed; M failed; …` (`None` where a line is missing).
pub fn libtest_counts(stdout: &str) -> (Option<usize>, Option<usize>, Option<usize>) {
    let running = stdout.lines().find_map(|l| {
        let rest = l.strip_prefix("running ")?;
        let n = rest.strip_suffix(" tests").or(rest.strip_suffix(" test"))?;
        n.parse().ok()
    });
    let result = stdout
        .lines()
        .find_map(|l| l.strip_prefix("test result: "))
        .unwrap_or("");
    let count = |what: &str| {
        result.split(';').find_map(|part| {
            let part = part.trim();
            let part = part.split_once(". ").map_or(part, |(_, p)| p);
            part.strip_suffix(what)?.trim().parse().ok()
        })
    };
    (running, count("passed"), count("failed"))
}

/// Asserts that a child run of this test binary (`--exact NAME`) ran exactly one test, and that it passed
/// (`passed`) or failed: a name filter that matches nothing runs 0 tests and exits 0, which must not pass.
pub fn assert_ran_one_test(out: &Output, passed: bool) {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let want = if passed {
        (Some(1), Some(1), Some(0))
    } else {
        (Some(1), Some(0), Some(1))
    };
    assert_eq!(
        libtest_counts(&stdout),
        want,
        "the child must run exactly one test, which must {}:\n{stdout}\n{stderr}",
        if passed { "pass" } else { "fail" }
    );
    assert_eq!(
        out.status.success(),
        passed,
        "child exit status {:?}:\n{stdout}\n{stderr}",
        out.status
    );
}

/// Every file under `dir` with its length and a hash of its bytes (FNV-1a), by relative path: what "the input
/// tree hashes the same before and after the command" compares.
pub fn tree(dir: &std::path::Path) -> std::collections::BTreeMap<PathBuf, (u64, u64)> {
    fn walk(
        root: &std::path::Path,
        dir: &std::path::Path,
        out: &mut std::collections::BTreeMap<PathBuf, (u64, u64)>,
    ) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let bytes = std::fs::read(&p).unwrap();
                let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
                    (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3)
                });
                out.insert(
                    p.strip_prefix(root).unwrap().to_path_buf(),
                    (bytes.len() as u64, hash),
                );
            }
        }
    }
    let mut out = std::collections::BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// Runs the built `rigcal` binary with `args`.
pub fn rigcal(args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_rigcal"))
        .args(args)
        .output()
        .unwrap()
}
