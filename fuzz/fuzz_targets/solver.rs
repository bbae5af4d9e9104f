//! The solver fed arbitrary point and corner input: the example recording (docs/real-rig.md) with its scans
//! and corners corrupted as the fuzzer chooses (non-finite, huge or displaced coordinates, points dropped or
//! added, corners moved, logged positions changed, frames dropped), solved by a method it chooses. The
//! solve returns an error or a calibration, never panics, and every sensor it calls calibrated has a finite
//! pose.
#![no_main]
mod common;

use std::sync::OnceLock;

use arbitrary::{Arbitrary, Unstructured};
use rigcal::solve::{self, Method, ScanPoint, SolveInput, SubPixelDetector};

#[global_allocator]
static ALLOC: common::Bounded = common::Bounded;

fn base() -> &'static SolveInput {
    static BASE: OnceLock<SolveInput> = OnceLock::new();
    BASE.get_or_init(|| {
        solve::recorded::load(&common::example_dataset(), Some(&SubPixelDetector))
            .expect("the example recording loads")
            .0
    })
}

/// A coordinate as the fuzzer picks it: a special value or a displacement of the original.
#[derive(Arbitrary, Debug)]
enum Value {
    NaN,
    Inf,
    NegInf,
    Huge,
    Zero,
    Offset(i16),
    Raw(f64),
}

impl Value {
    fn apply(&self, v: f64) -> f64 {
        match self {
            Value::NaN => f64::NAN,
            Value::Inf => f64::INFINITY,
            Value::NegInf => f64::NEG_INFINITY,
            Value::Huge => 1e308,
            Value::Zero => 0.0,
            Value::Offset(d) => v + f64::from(*d) * 1e-3,
            Value::Raw(r) => *r,
        }
    }
}

#[derive(Arbitrary, Debug)]
enum Edit {
    Point {
        frame: u8,
        lidar: bool,
        index: u16,
        axis: u8,
        value: Value,
    },
    Truncate {
        frame: u8,
        lidar: bool,
        keep: u16,
    },
    Duplicate {
        frame: u8,
        lidar: bool,
        index: u16,
        times: u8,
    },
    Corner {
        frame: u8,
        index: u8,
        axis: bool,
        value: Value,
    },
    DropCorners {
        frame: u8,
    },
    Logged {
        frame: u8,
        target: u8,
        axis: bool,
        value: Value,
    },
    DropFrame {
        frame: u8,
    },
}

fn pick<T>(v: &mut [T], i: usize) -> Option<&mut T> {
    let n = v.len();
    if n == 0 {
        None
    } else {
        v.get_mut(i % n)
    }
}

fn scan_of(input: &mut SolveInput, frame: u8, lidar: bool) -> Option<&mut Vec<ScanPoint>> {
    let f = pick(&mut input.frames, usize::from(frame))?;
    let key = f.scans.keys().nth(usize::from(lidar)).cloned()?;
    f.scans.get_mut(&key).map(|s| &mut s.points)
}

fn apply(input: &mut SolveInput, edit: &Edit) {
    match *edit {
        Edit::Point {
            frame,
            lidar,
            index,
            axis,
            ref value,
        } => {
            if let Some(p) = scan_of(input, frame, lidar).and_then(|s| pick(s, usize::from(index)))
            {
                let i = usize::from(axis) % 3;
                p.xyz[i] = value.apply(p.xyz[i]);
                p.range_m = (p.xyz[0].powi(2) + p.xyz[1].powi(2) + p.xyz[2].powi(2)).sqrt();
            }
        }
        Edit::Truncate { frame, lidar, keep } => {
            if let Some(s) = scan_of(input, frame, lidar) {
                s.truncate(usize::from(keep));
            }
        }
        Edit::Duplicate {
            frame,
            lidar,
            index,
            times,
        } => {
            if let Some(s) = scan_of(input, frame, lidar) {
                if let Some(p) = pick(s, usize::from(index)).cloned() {
                    s.extend(std::iter::repeat_n(p, usize::from(times)));
                }
            }
        }
        Edit::Corner {
            frame,
            index,
            axis,
            ref value,
        } => {
            if let Some(c) = pick(&mut input.frames, usize::from(frame))
                .and_then(|f| f.board_corners_px.as_mut())
                .and_then(|c| pick(c, usize::from(index)))
            {
                let i = usize::from(axis);
                c[i] = value.apply(c[i]);
            }
        }
        Edit::DropCorners { frame } => {
            if let Some(f) = pick(&mut input.frames, usize::from(frame)) {
                f.board_corners_px = None;
            }
        }
        Edit::Logged {
            frame,
            target,
            axis,
            ref value,
        } => {
            if let Some(t) = pick(&mut input.frames, usize::from(frame))
                .and_then(|f| pick(&mut f.targets, usize::from(target)))
            {
                let i = usize::from(axis);
                t.approx_position_m[i] = value.apply(t.approx_position_m[i]);
            }
        }
        Edit::DropFrame { frame } => {
            if !input.frames.is_empty() {
                let n = input.frames.len();
                input.frames.remove(usize::from(frame) % n);
            }
        }
    }
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let mut u = Unstructured::new(data);
    let Ok(method) = u.int_in_range(0..=2u8) else {
        return;
    };
    let Ok(edits) = Vec::<Edit>::arbitrary(&mut u) else {
        return;
    };
    let mut input = base().clone();
    for e in edits.iter().take(64) {
        apply(&mut input, e);
    }
    let method = [Method::Paper, Method::Exact, Method::Joint][usize::from(method)];
    if let Ok(cal) = solve::solve(&input, method) {
        for s in cal.sensors.iter().filter(|s| s.calibrated) {
            assert!(
                s.translation_m
                    .iter()
                    .chain(&s.rotation_deg)
                    .all(|v| v.is_finite()),
                "{} called calibrated at a non-finite pose: {:?} {:?}",
                s.name,
                s.translation_m,
                s.rotation_deg
            );
        }
    }
});
