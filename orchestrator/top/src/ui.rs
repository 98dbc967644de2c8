//! The terminal UI: [`render`] draws a snapshot (a pure function of it, tested on ratatui's
//! `TestBackend`), [`run_live`] is the interactive loop. The terminal is put back (raw mode off,
//! main screen, cursor shown) on every way out: `q`/Esc, Ctrl-C, SIGINT/SIGTERM, the run's end,
//! an error (by the guard's `Drop`) and a panic (ratatui's panic hook).

use crate::model::{Model, Snapshot};
use crate::monitor::Monitor;
use crate::TopError;
use copilot_ipc::{now_ns, signals};
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Paragraph, Row, Table};
use ratatui::{DefaultTerminal, Frame};
use std::time::Duration;

/// Why the live view ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// `q` or Esc.
    Quit,
    /// Ctrl-C in the view, or SIGINT/SIGTERM.
    Interrupted,
    /// The run's last step was shown.
    Finished,
    /// The run stopped publishing (its orchestrator is gone) before its last step.
    Ended,
}

/// The run has been silent this long: say so in the header, and look whether it is gone.
const STALL_MS: f64 = 1000.0;

/// The status word of the header.
pub fn status(s: &Snapshot) -> String {
    if s.finished {
        "finished".into()
    } else if s.age_ms > STALL_MS {
        format!("stalled: no frame for {:.1} s", s.age_ms / 1000.0)
    } else {
        "live".into()
    }
}

fn header(s: &Snapshot) -> Paragraph<'static> {
    let line1 = format!(
        "run {}   scheme {}   step {}/{}   {:.1} steps/s   degraded steps {}   [{}]",
        s.run,
        s.scheme,
        s.step,
        s.steps_requested,
        s.steps_per_s,
        s.degraded_steps,
        status(s)
    );
    let t = &s.totals;
    let line2 = format!(
        "visible {}  invisible {}  fails {}  blocks {}  halts {}  reward {:.1}   frames {} (unseen {}, rejected {})",
        t.visible,
        t.invisible,
        t.fails,
        t.blocks,
        t.halts,
        t.reward,
        s.frames_received,
        s.frames_unseen,
        s.frames_rejected
    );
    Paragraph::new(vec![Line::from(line1), Line::from(line2)])
        .block(Block::bordered().title(" copilot top "))
}

fn roles(s: &Snapshot) -> Table<'static> {
    let rows = s.roles.iter().map(|r| {
        let style = match r.state.as_str() {
            "alive" => Style::default().fg(Color::Green),
            "stopped" => Style::default().fg(Color::Yellow),
            _ => Style::default().fg(Color::Red),
        };
        Row::new(vec![
            r.role.clone(),
            r.state.clone(),
            r.restarts.to_string(),
            r.misses.map_or_else(|| "-".to_string(), |m| m.to_string()),
            r.malformed.to_string(),
        ])
        .style(style)
    });
    Table::new(
        rows,
        [
            Constraint::Length(9),
            Constraint::Length(9),
            Constraint::Length(9),
            Constraint::Length(9),
            Constraint::Length(10),
        ],
    )
    .header(
        Row::new(vec!["role", "state", "restarts", "misses", "malformed"])
            .style(Style::default().add_modifier(Modifier::BOLD)),
    )
    .block(Block::bordered().title(" roles "))
}

fn stages(s: &Snapshot) -> Table<'static> {
    let rows = s.stages.iter().map(|st| {
        Row::new(vec![
            st.stage.clone(),
            format!("{:.1}", st.p50_us),
            format!("{:.1}", st.p99_us),
            format!("{:.1}", st.max_us),
            st.n.to_string(),
            st.what.clone(),
        ])
    });
    Table::new(
        rows,
        [
            Constraint::Length(17),
            Constraint::Length(10),
            Constraint::Length(10),
            Constraint::Length(10),
            Constraint::Length(6),
            Constraint::Min(10),
        ],
    )
    .header(
        Row::new(vec!["stage", "p50", "p99", "max", "n", "what"])
            .style(Style::default().add_modifier(Modifier::BOLD)),
    )
    .block(Block::bordered().title(format!(
        " latency (us) over the last {} steps (window {}) ",
        s.window_steps, s.window
    )))
}

/// Draw a snapshot (`None`: nothing received yet) into `area`.
pub fn render_into(frame: &mut Frame<'_>, area: Rect, snap: Option<&Snapshot>) {
    let Some(s) = snap else {
        frame.render_widget(
            Paragraph::new("waiting for the first telemetry frame ...")
                .block(Block::bordered().title(" copilot top ")),
            area,
        );
        return;
    };
    let role_rows = u16::try_from(s.roles.len()).unwrap_or(5);
    let [head, role_area, stage_area, foot] = Layout::vertical([
        Constraint::Length(4),
        Constraint::Length(role_rows + 3),
        Constraint::Min(4),
        Constraint::Length(1),
    ])
    .areas(area);
    frame.render_widget(header(s), head);
    frame.render_widget(roles(s), role_area);
    frame.render_widget(stages(s), stage_area);
    frame.render_widget(Paragraph::new("q: quit"), foot);
}

/// Draw a snapshot over the whole frame.
pub fn render(frame: &mut Frame<'_>, snap: Option<&Snapshot>) {
    let area = frame.area();
    render_into(frame, area, snap);
}

/// The terminal in raw mode on the alternate screen, put back when dropped.
struct Tui {
    terminal: DefaultTerminal,
}

impl Tui {
    fn enter() -> Result<Tui, TopError> {
        // Restores on panic too (ratatui installs the hook).
        match ratatui::try_init() {
            Ok(terminal) => Ok(Tui { terminal }),
            Err(e) => {
                // Raw mode may already be on when entering the alternate screen failed.
                let _ = ratatui::try_restore();
                Err(e.into())
            }
        }
    }
}

impl Drop for Tui {
    fn drop(&mut self) {
        if let Err(e) = self.terminal.show_cursor() {
            tracing::warn!(error = %e, "showing the cursor again");
        }
        if let Err(e) = ratatui::try_restore() {
            tracing::warn!(error = %e, "restoring the terminal");
        }
    }
}

/// A key that ends the view, among those pressed since the last look (never blocks).
fn keys() -> Result<Option<Exit>, TopError> {
    while event::poll(Duration::ZERO)? {
        if let Event::Key(k) = event::read()? {
            if k.kind != KeyEventKind::Press {
                continue;
            }
            match k.code {
                KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => {
                    return Ok(Some(Exit::Interrupted))
                }
                KeyCode::Char('q') | KeyCode::Char('Q') | KeyCode::Esc => {
                    return Ok(Some(Exit::Quit))
                }
                _ => {}
            }
        }
    }
    Ok(None)
}

/// The live view: take frames as they come (sleeping on the telemetry event in between), redraw
/// every `refresh`, until a key, a signal or the run's end. Returns why it ended; the terminal
/// is restored before this returns, whichever way.
pub fn run_live(monitor: &Monitor, model: &mut Model, refresh: Duration) -> Result<Exit, TopError> {
    let refresh_ns = u64::try_from(refresh.as_nanos()).unwrap_or(u64::MAX).max(1);
    let mut tui = Tui::enter()?;
    let mut next_draw = 0u64;
    let mut next_look = now_ns().saturating_add(1_000_000_000);
    loop {
        if signals::shutdown_requested() {
            return Ok(Exit::Interrupted);
        }
        let now = now_ns();
        // Keys are looked at after every wake-up: at least every 50 ms (the wait's slice).
        monitor.poll(model, next_draw.saturating_sub(now))?;
        if let Some(exit) = keys()? {
            return Ok(exit);
        }
        let now = now_ns();
        let finished = model.finished();
        if now >= next_draw || finished {
            let snap = model.snapshot(now);
            tui.terminal.draw(|f| render(f, snap.as_ref()))?;
            next_draw = now.saturating_add(refresh_ns);
        }
        if finished {
            return Ok(Exit::Finished);
        }
        if now >= next_look {
            next_look = now.saturating_add(1_000_000_000);
            let silent = model.snapshot(now).is_some_and(|s| s.age_ms > STALL_MS);
            if silent && !monitor.publishing()? {
                return Ok(Exit::Ended);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_core::scheme::Scheme;
    use copilot_protocol::frames::{role_state, TelemetryFrame};
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;

    fn screen(snap: Option<&Snapshot>, w: u16, h: u16) -> String {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| render(f, snap)).unwrap();
        let buf = t.backend().buffer().clone();
        let mut s = String::new();
        for y in 0..h {
            for x in 0..w {
                s.push_str(buf[(x, y)].symbol());
            }
            s.push('\n');
        }
        s
    }

    fn snapshot() -> Snapshot {
        let mut m = Model::new("demo", 1000);
        for step in 0..50u64 {
            let mut f = TelemetryFrame::new(1, step);
            f.header.sent_ns = 1_000_000 + step * 5_000_000;
            f.steps_requested = 1000;
            f.scheme = Scheme::CoFb.code();
            f.role_state = [
                role_state::ALIVE,
                role_state::ABSENT,
                role_state::ALIVE,
                role_state::ALIVE,
                role_state::DOWN,
            ];
            f.restarts[4] = 1;
            f.misses = [0, 2, 9];
            if step > 0 {
                f.stage_ns[0] = 30_000 + step as u32;
                f.stage_ns[9] = 120_000;
            }
            m.push(&f);
        }
        m.snapshot(1_000_000 + 49 * 5_000_000).unwrap()
    }

    #[test]
    fn the_view_shows_roles_stages_and_the_scheme() {
        let s = snapshot();
        let text = screen(Some(&s), 120, 40);
        for w in [
            "run demo",
            "scheme co-fb",
            "step 49/1000",
            "200.0 steps/s",
            "[live]",
            "roles",
            "env",
            "human",
            "td3",
            "blocker",
            "p50",
            "p99",
            "state->human",
            "end-to-end",
            "120.0",
            "q: quit",
        ] {
            assert!(text.contains(w), "{w:?} missing in\n{text}");
        }
        // The EEG source is not part of this run; the blocker is down.
        assert!(!text.contains(" eeg "), "{text}");
        let blocker = text.lines().find(|l| l.contains("blocker")).unwrap();
        assert!(
            blocker.contains("down") && blocker.contains('9'),
            "{blocker}"
        );
    }

    #[test]
    fn before_the_first_frame_it_says_it_waits_and_a_small_terminal_does_not_panic() {
        assert!(screen(None, 80, 10).contains("waiting for the first telemetry frame"));
        let s = snapshot();
        let tiny = screen(Some(&s), 20, 5);
        assert_eq!(tiny.lines().count(), 5);
    }

    #[test]
    fn a_silent_or_finished_run_says_so() {
        let mut s = snapshot();
        s.age_ms = 3500.0;
        assert_eq!(status(&s), "stalled: no frame for 3.5 s");
        s.finished = true;
        assert_eq!(status(&s), "finished");
        assert!(screen(Some(&s), 120, 40).contains("[finished]"));
    }
}
