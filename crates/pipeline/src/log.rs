//! What the pipeline commands print on stderr: a progress bar with counts and the current file
//! on a terminal, plain lines otherwise (CI logs), less with `--quiet`, more with `--verbose`.

use std::borrow::Cow;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

/// Longest value from the user (a configuration value, a glob) echoed in a message, in characters.
pub const MAX_ECHO: usize = 200;

/// Text as printed on one line: control characters (a newline in a file name, an escape
/// sequence) written as escapes (`\n`, `\u{1b}`), everything else as it is.
pub fn shown(s: &str) -> Cow<'_, str> {
    if !s.chars().any(char::is_control) {
        return Cow::Borrowed(s);
    }
    let mut out = String::with_capacity(s.len() + 8);
    for c in s.chars() {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    Cow::Owned(out)
}

/// A value echoed in a message: [`shown`], cut after `max` characters with an ellipsis and the
/// full length (`aaaa… (100000000 characters)`).
pub fn capped(s: &str, max: usize) -> String {
    match s.char_indices().nth(max) {
        None => shown(s).into_owned(),
        Some((cut, _)) => format!("{}… ({} characters)", shown(&s[..cut]), s.chars().count()),
    }
}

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
        let line = shown(line);
        let line = line.as_ref();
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
            b.set_message(shown(name).into_owned());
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_characters_are_escaped_and_long_values_cut() {
        assert_eq!(shown("in/walk.bvh"), "in/walk.bvh");
        assert_eq!(shown("in/a\nb\u{1b}[31m.bvh"), "in/a\\nb\\u{1b}[31m.bvh");
        assert_eq!(capped("abc", 3), "abc");
        assert_eq!(capped("abcd", 3), "abc… (4 characters)");
        assert_eq!(capped("ééééé\n", 2), "éé… (6 characters)");
        assert_eq!(capped("a\nb", 5), "a\\nb");
    }
}
