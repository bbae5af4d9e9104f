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

/// The top-level entries of docs/architecture.md's module tree (`├── name` at the first level).
fn documented_top_level() -> Vec<String> {
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/architecture.md"))
            .expect("docs/architecture.md");
    let tree = doc
        .split("```text\nsrc/\n")
        .nth(1)
        .and_then(|t| t.split("```").next())
        .expect("docs/architecture.md has a ```text block starting with `src/`");
    tree.lines()
        .filter_map(|l| {
            l.strip_prefix("├── ")
                .or_else(|| l.strip_prefix("└── "))
                .and_then(|rest| rest.split_whitespace().next())
                .map(str::to_string)
        })
        .collect()
}

/// docs/architecture.md and the module tree agree: every module `src/lib.rs` declares has its line in the
/// doc's tree, and every entry of the tree exists under `src/`.
#[test]
fn the_architecture_doc_lists_every_top_level_module() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let lib = std::fs::read_to_string(root.join("lib.rs")).unwrap();
    let modules: Vec<&str> = lib
        .lines()
        .filter_map(|l| {
            let l = l.trim();
            l.strip_prefix("pub mod ")
                .or_else(|| l.strip_prefix("mod "))
                .and_then(|m| m.strip_suffix(';'))
        })
        .collect();
    assert!(modules.len() >= 15, "modules of src/lib.rs: {modules:?}");
    let documented = documented_top_level();
    let missing: Vec<&&str> = modules
        .iter()
        .filter(|m| {
            !documented
                .iter()
                .any(|d| d == &format!("{m}.rs") || d == &format!("{m}/"))
        })
        .collect();
    assert!(
        missing.is_empty(),
        "modules without a line in docs/architecture.md's tree: {missing:?}"
    );
    let stale: Vec<&String> = documented
        .iter()
        .filter(|d| !root.join(d.trim_end_matches('/')).exists())
        .collect();
    assert!(
        stale.is_empty(),
        "docs/architecture.md names what src/ does not have: {stale:?}"
    );
}
