//! The module boundaries the pipeline rests on (docs/conventions.md, "What the solver is told").

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// `solve` reads only the operator's rig description and what a rig records: it names no simulator module,
/// not even through the scenario's types (whose sensor models carry the simulator's settings).
#[test]
fn the_solver_names_no_simulator_module() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/solve");
    let mut files = Vec::new();
    rust_files(&root, &mut files);
    assert!(files.len() > 10, "{} files under src/solve", files.len());
    let forbidden = [
        "crate::scenario",
        "crate::sensors",
        "crate::scene",
        "crate::generate",
        "crate::stress",
        "crate::verify",
        "rigcal::scenario",
    ];
    let mut found = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (n, line) in text.lines().enumerate() {
            let code = line.split("//").next().unwrap_or("");
            for m in forbidden {
                if code.contains(m) {
                    found.push(format!("{}:{}: {}", f.display(), n + 1, line.trim()));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "src/solve names the simulator:\n{}",
        found.join("\n")
    );
}
