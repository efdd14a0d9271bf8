//! What the pipeline commands print on stderr: a progress bar with counts and the current file
//! on a terminal, plain lines otherwise (CI logs), less with `--quiet`, more with `--verbose`.

use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

/// How much to print.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verbosity {
    /// Failures, warnings and the summary only.
    Quiet,
    /// Also one line per file converted or removed (or a progress bar on a terminal).
    Normal,
    /// Also every up-to-date file and the full report line of every conversion; no bar.
    Verbose,
}

/// The output of one command run; shared by the worker threads.
#[derive(Debug)]
pub struct Log {
    verbosity: Verbosity,
    terminal: bool,
    bar: Mutex<Option<ProgressBar>>,
}

impl Log {
    /// A log at a verbosity; `terminal` (stderr is a terminal) allows a progress bar at `Normal`.
    pub fn new(verbosity: Verbosity, terminal: bool) -> Log {
        Log {
            verbosity,
            terminal,
            bar: Mutex::new(None),
        }
    }

    fn bar(&self) -> Option<ProgressBar> {
        self.bar.lock().ok().and_then(|b| b.clone())
    }

    fn print(&self, line: &str) {
        match self.bar() {
            Some(b) => b.println(line),
            None => eprintln!("{line}"),
        }
    }

    /// Prints at every verbosity: failures, warnings, summaries.
    pub fn always(&self, line: &str) {
        self.print(line);
    }

    /// Prints one line per file handled, unless quiet or a progress bar shows the files instead.
    pub fn info(&self, line: &str) {
        if self.verbosity != Verbosity::Quiet && self.bar().is_none() {
            self.print(line);
        }
    }

    /// Prints only with `--verbose`.
    pub fn detail(&self, line: &str) {
        if self.verbosity == Verbosity::Verbose {
            self.print(line);
        }
    }

    /// Starts a progress bar over `total` files (only on a terminal at normal verbosity).
    pub fn begin(&self, total: usize) {
        if !(self.terminal && self.verbosity == Verbosity::Normal && total > 0) {
            return;
        }
        let bar = ProgressBar::new(total as u64);
        if let Ok(style) = ProgressStyle::with_template(
            "{bar:30.cyan/blue} {pos}/{len} converted, {elapsed} {wide_msg}",
        ) {
            bar.set_style(style);
        }
        if let Ok(mut b) = self.bar.lock() {
            *b = Some(bar);
        }
    }

    /// Shows the file being converted on the bar.
    pub fn working_on(&self, name: &str) {
        if let Some(b) = self.bar() {
            b.set_message(name.to_string());
        }
    }

    /// Counts one file done on the bar.
    pub fn step(&self) {
        if let Some(b) = self.bar() {
            b.inc(1);
        }
    }

    /// Removes the bar (before the summary).
    pub fn end(&self) {
        if let Ok(mut b) = self.bar.lock() {
            if let Some(bar) = b.take() {
                bar.finish_and_clear();
            }
        }
    }
}
