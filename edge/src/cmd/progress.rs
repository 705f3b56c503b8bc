//! Progress bars for long commands: drawn on a terminal; elsewhere (a log
//! file under `nohup`, CI) the bar's line is printed plainly at most every
//! [`LOG_EVERY`], so that a long run still says how far it is.

use indicatif::{HumanDuration, ProgressBar, ProgressDrawTarget, ProgressState, ProgressStyle, TermLike};
use std::fmt;
use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// How often a bar is printed when stderr is not a terminal.
pub const LOG_EVERY: Duration = Duration::from_secs(30);

/// A bar of `len` steps drawn with `template` (indicatif's syntax) on stderr.
pub fn bar(len: u64, template: &str) -> anyhow::Result<ProgressBar> {
    Ok(ProgressBar::with_draw_target(Some(len), stderr_target()).with_style(style(template, 0)?))
}

/// `template` with `{eta}` from the mean rate since the bar started, the
/// first `from` steps (done before it) excluded. indicatif's own estimate
/// weights the last few seconds, so one long step (toot's evaluation of
/// the test phase between two frames) made it read hours or days.
fn style(template: &str, from: u64) -> anyhow::Result<ProgressStyle> {
    let eta = move |state: &ProgressState, w: &mut dyn fmt::Write| {
        let done = state.pos().saturating_sub(from);
        let left = state.len().unwrap_or(0).saturating_sub(state.pos());
        if done > 0 {
            let eta = state.elapsed().mul_f64(left as f64 / done as f64);
            // A bar's text has nowhere to report a formatting error.
            let _ = write!(w, "{:#}", HumanDuration(eta));
        }
    };
    Ok(ProgressStyle::with_template(template)?.with_key("eta", eta))
}

/// [`bar`] for a resumed run with `done` of its `len` steps behind it: its
/// rate and ETA count only the steps from here (indicatif would take the
/// jump to `done` for work done in no time). It is hidden until then, so
/// that not even its first line shows that rate, and stays hidden when no
/// step is left: a finished bar would show only that rate and no message.
pub fn resumed_bar(len: u64, done: u64, template: &str) -> anyhow::Result<ProgressBar> {
    if done >= len {
        return Ok(ProgressBar::hidden());
    }
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::hidden())
        .with_style(style(template, done)?);
    bar.set_position(done);
    bar.reset_elapsed();
    bar.set_draw_target(stderr_target());
    Ok(bar)
}

/// stderr: a terminal, or [`LogLines`] when it is not one.
fn stderr_target() -> ProgressDrawTarget {
    if std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::term_like_with_hz(Box::new(LogLines::default()), 1)
    }
}

/// A "terminal" that prints the bar's text as whole lines, at most every
/// [`LOG_EVERY`], and ignores cursor movements.
#[derive(Debug, Default)]
struct LogLines {
    last: Mutex<Option<Instant>>,
}

impl LogLines {
    fn print(&self, line: &str) -> std::io::Result<()> {
        let mut last = self.last.lock().expect("progress log lock poisoned");
        let line = line.trim();
        if line.is_empty() || last.is_some_and(|t| t.elapsed() < LOG_EVERY) {
            return Ok(());
        }
        *last = Some(Instant::now());
        writeln!(std::io::stderr(), "{line}")
    }
}

impl TermLike for LogLines {
    fn width(&self) -> u16 {
        100
    }

    fn move_cursor_up(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }

    fn move_cursor_down(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }

    fn move_cursor_right(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }

    fn move_cursor_left(&self, _: usize) -> std::io::Result<()> {
        Ok(())
    }

    fn write_line(&self, s: &str) -> std::io::Result<()> {
        self.print(s)
    }

    fn write_str(&self, s: &str) -> std::io::Result<()> {
        self.print(s)
    }

    fn clear_line(&self) -> std::io::Result<()> {
        Ok(())
    }

    fn flush(&self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}
