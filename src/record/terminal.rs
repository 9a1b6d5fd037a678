//! The thin event loop of the recording app: raw-mode terminal, real-time 7.5 Hz ticks, key
//! events to the state machine, drawing with `ui`. The terminal is restored on every exit
//! path (quit, errors, panics); the demonstration in progress is finalised by the session.

use std::io::IsTerminal;
use std::time::{Duration, Instant};

use crossterm::event::{
    self, Event, KeyboardEnhancementFlags, PopKeyboardEnhancementFlags,
    PushKeyboardEnhancementFlags,
};
use crossterm::execute;
use crossterm::terminal::{
    EnterAlternateScreen, LeaveAlternateScreen, disable_raw_mode, enable_raw_mode,
};
use ratatui::Terminal;
use ratatui::backend::CrosstermBackend;

use super::app::{App, Command};
use super::ui::{MIN_SIZE, ui};

/// Puts the terminal back as it was; used by the guard and the panic hook.
fn restore(enhanced: bool) {
    let mut out = std::io::stdout();
    if enhanced {
        let _ = execute!(out, PopKeyboardEnhancementFlags);
    }
    let _ = disable_raw_mode();
    let _ = execute!(out, LeaveAlternateScreen, crossterm::cursor::Show);
}

struct Guard {
    enhanced: bool,
}

impl Drop for Guard {
    fn drop(&mut self) {
        restore(self.enhanced);
    }
}

/// Checks that we run in an interactive terminal of at least [`MIN_SIZE`].
pub fn check() -> anyhow::Result<()> {
    if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
        anyhow::bail!(
            "mtnav record needs an interactive terminal (stdin and stdout); to record without one, use --auto (the scripted demonstrator)"
        );
    }
    let (w, h) = crossterm::terminal::size()?;
    if w < MIN_SIZE.0 || h < MIN_SIZE.1 {
        anyhow::bail!(
            "terminal too small: mtnav record needs at least {}×{} characters, this one is {w}×{h}",
            MIN_SIZE.0,
            MIN_SIZE.1
        );
    }
    Ok(())
}

/// Runs the app until the user quits. Errors (not a terminal, too small, I/O) are returned
/// with a clear message; the demonstration in progress is kept (marked incomplete).
pub fn run(mut app: App) -> anyhow::Result<App> {
    check()?;
    enable_raw_mode()?;
    let mut out = std::io::stdout();
    execute!(out, EnterAlternateScreen)?;
    let enhanced = matches!(
        crossterm::terminal::supports_keyboard_enhancement(),
        Ok(true)
    ) && execute!(
        out,
        PushKeyboardEnhancementFlags(KeyboardEnhancementFlags::REPORT_EVENT_TYPES)
    )
    .is_ok();
    app.key_releases = enhanced;
    let _guard = Guard { enhanced };
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        restore(enhanced);
        previous(info);
    }));
    let mut terminal = Terminal::new(CrosstermBackend::new(std::io::stdout()))?;
    let period = Duration::from_secs_f64(1.0 / app.session.env().sim().config().control_hz);
    let mut next_tick = Instant::now() + period;
    loop {
        terminal.draw(|f| ui(f, &app))?;
        let timeout = next_tick.saturating_duration_since(Instant::now());
        // A resize needs nothing but the next draw; other events are ignored.
        if event::poll(timeout)?
            && let Event::Key(key) = event::read()?
            && app.on_key(key)? == Command::Quit
        {
            break;
        }
        if Instant::now() >= next_tick {
            app.tick()?;
            next_tick += period;
            // After a stall (e.g. a slow step), do not try to catch up with a burst of steps.
            if next_tick < Instant::now() {
                next_tick = Instant::now() + period;
            }
        }
    }
    let _ = std::panic::take_hook();
    Ok(app)
}
