//! The library's [`Progress`] drawn as an indicatif bar on stderr.

use indicatif::{ProgressBar, ProgressStyle};
use rigcal::progress::Progress;

/// A progress bar for `generate` (frames) or `stress` (points); hidden with `--quiet`.
pub struct Bar {
    bar: ProgressBar,
}

impl Bar {
    pub fn new(visible: bool) -> Self {
        Self {
            bar: if visible {
                ProgressBar::new(0)
            } else {
                ProgressBar::hidden()
            },
        }
    }
}

impl Progress for Bar {
    fn start(&self, task: &str, unit: &str, total: u64) {
        self.bar.set_length(total);
        self.bar.set_position(0);
        self.bar.set_style(
            ProgressStyle::with_template(&format!(
                "{{prefix:>10}} [{{bar:40}}] {{pos}}/{{len}} {unit} {{elapsed}}<{{eta}} {{msg}}"
            ))
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        self.bar.set_prefix(task.to_string());
        self.bar.reset_elapsed();
    }
    fn current(&self, what: &str) {
        self.bar.set_message(what.to_string());
    }
    fn advance(&self, steps: u64) {
        self.bar.inc(steps);
    }
    fn note(&self, line: &str) {
        self.bar.println(line);
    }
    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
