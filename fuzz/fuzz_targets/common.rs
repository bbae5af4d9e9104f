#![allow(dead_code)] // each target uses part of it
//! Shared by every target: an allocator that aborts on any single allocation over 1 GiB (the fuzzing bound of
//! docs/fuzzing.md, whatever the sanitizer), and a scratch dataset directory for the readers that take paths.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};

/// Largest single allocation a reader may make on any input.
pub const MAX_ALLOCATION: usize = 1 << 30;

pub struct Bounded;

unsafe impl GlobalAlloc for Bounded {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        System.alloc(layout)
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        System.alloc_zeroed(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        check(new_size);
        System.realloc(ptr, layout, new_size)
    }
}

fn check(size: usize) {
    if size > MAX_ALLOCATION {
        // No allocation (and so no panic message) from here: write and abort, which libFuzzer reports.
        let msg = b"rigcal-fuzz: an allocation over 1 GiB\n";
        unsafe {
            libc_write(msg.as_ptr(), msg.len());
        }
        std::process::abort();
    }
}

extern "C" {
    #[link_name = "write"]
    fn write_fd(fd: i32, buf: *const u8, count: usize) -> isize;
}

unsafe fn libc_write(buf: *const u8, len: usize) {
    let _ = write_fd(2, buf, len);
}

/// The committed real-rig example (docs/real-rig.md): a valid manifest, capture log and scans to vary.
pub fn example_dataset() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets/real-paper")
}

/// A per-process scratch dataset directory in memory-backed storage where there is one: the example's
/// manifest and capture log, and its frame directories linked (never written).
pub fn scratch_dataset() -> &'static Path {
    static DIR: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let base = if Path::new("/dev/shm").is_dir() {
            PathBuf::from("/dev/shm")
        } else {
            std::env::temp_dir()
        };
        let dir = base.join(format!("rigcal-fuzz-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch directory");
        let src = example_dataset();
        for f in ["manifest.json", "capture_log.json"] {
            std::fs::copy(src.join(f), dir.join(f)).expect("example dataset");
        }
        std::os::unix::fs::symlink(
            std::fs::canonicalize(src.join("frames")).expect("example frames"),
            dir.join("frames"),
        )
        .expect("frames link");
        dir
    })
}
