//! A run's progress on the terminal: a long run (a small period, a long path, a robot
//! model, `hil` in real time) says where it is once a second on stderr, on one line that
//! it clears at the end, so a researcher can tell a slow run from a stuck one.
//!
//! Off unless the CLI turns it on ([`show_on_terminal`]) for `run` and `hil` with stderr
//! a terminal: tests, sweeps (whose runs go in parallel, under their own progress bar)
//! and scripts reading stderr see nothing. A run shorter than the interval prints
//! nothing at all.

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

static ON: AtomicBool = AtomicBool::new(false);

/// How often the line is rewritten.
pub const EVERY: Duration = Duration::from_secs(1);

/// Shows the progress of the runs of this process from now on, if stderr is a terminal.
pub fn show_on_terminal() {
    ON.store(std::io::stderr().is_terminal(), Ordering::Relaxed);
}

/// One run's progress line.
pub struct Progress {
    out: Option<Box<dyn Write>>,
    every: Duration,
    started: Instant,
    next: Instant,
    shown: bool,
}

impl std::fmt::Debug for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Progress").field("on", &self.out.is_some()).field("shown", &self.shown).finish()
    }
}

impl Progress {
    /// On stderr if progress is shown ([`show_on_terminal`]), else silent.
    #[must_use]
    pub fn for_run() -> Self {
        let out: Option<Box<dyn Write>> =
            if ON.load(Ordering::Relaxed) { Some(Box::new(std::io::stderr())) } else { None };
        Self::to(out, EVERY)
    }

    /// On `out` (`None`: silent), rewritten every `every`.
    #[must_use]
    pub fn to(out: Option<Box<dyn Write>>, every: Duration) -> Self {
        let now = Instant::now();
        Self { out, every, started: now, next: now + every, shown: false }
    }

    /// Where the run is: `t_s` simulated of at most `max_s`, in `phase`, at arc length
    /// `arc_m` along the path (insertion). Cheap when nothing is due.
    pub fn update(&mut self, t_s: f64, max_s: f64, phase: &str, arc_m: Option<f64>) {
        let Some(out) = self.out.as_mut() else { return };
        let now = Instant::now();
        if now < self.next {
            return;
        }
        self.next = now + self.every;
        let arc = arc_m.map_or_else(String::new, |s| format!(", s = {:.2} mm", s * 1e3));
        let line = format!(
            "  {t_s:.1} s of at most {max_s:.0} s simulated, {phase}{arc} ({:.0} s elapsed)",
            self.started.elapsed().as_secs_f64()
        );
        // `\r` and erase-line: the same line, rewritten.
        let _ = write!(out, "\r\x1b[K{line}");
        let _ = out.flush();
        self.shown = true;
    }

    /// Clears the line, if one was written.
    pub fn finish(&mut self) {
        if let (Some(out), true) = (self.out.as_mut(), self.shown) {
            let _ = write!(out, "\r\x1b[K");
            let _ = out.flush();
        }
        self.shown = false;
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::*;

    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);

    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// Nothing before the first interval; then one rewritten line with the simulated
    /// time, the phase and the arc length; cleared at the end.
    #[test]
    fn the_line_says_where_the_run_is_and_is_cleared() {
        let sink = Shared::default();
        let mut p = Progress::to(Some(Box::new(sink.clone())), Duration::from_millis(20));
        p.update(1.0, 600.0, "approach", None);
        assert!(sink.0.lock().unwrap().is_empty(), "nothing before the interval");
        std::thread::sleep(Duration::from_millis(30));
        p.update(123.45, 600.0, "insertion", Some(0.04521));
        let text = String::from_utf8(sink.0.lock().unwrap().clone()).unwrap();
        assert!(
            text.starts_with("\r\x1b[K  123.5 s of at most 600 s simulated, insertion, s = 45.21 mm ("),
            "{text:?}"
        );
        drop(p);
        let text = String::from_utf8(sink.0.lock().unwrap().clone()).unwrap();
        assert!(text.ends_with("\r\x1b[K"), "cleared at the end: {text:?}");
    }

    /// Off by default: a run in a test, or in a sweep, writes nothing.
    #[test]
    fn off_unless_the_cli_turns_it_on() {
        assert!(Progress::for_run().out.is_none());
    }
}
