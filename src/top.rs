//! `firefleet top [RUN_DIR]`: a live terminal view of a running ipc run.
//!
//! It reads only what the run already writes — `status.json` in the run directory, which
//! the supervisor rewrites a few times a second — so watching never slows the lockstep, and
//! leaving (q, Esc, Ctrl-C) leaves the run untouched. Without RUN_DIR it attaches to the
//! newest run that is alive (its supervisor holds its lock in the run root). When the run
//! ends, top says how and exits.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Paragraph, Row, Table};

use firefleet_common::rundir::{RunStatus, STATUS_JSON};
use firefleet_ipc::namespace as ipc;
use firefleet_ipc::supervise::RUN_DIR_POINTER;

/// How often the view is refreshed.
const REFRESH: Duration = Duration::from_millis(250);

/// The run directory of the newest live run in this user's run root.
pub fn newest_live_run() -> anyhow::Result<PathBuf> {
    let root = ipc::run_root()?;
    let mut best: Option<(std::time::SystemTime, PathBuf)> = None;
    for e in std::fs::read_dir(&root)?.flatten() {
        let id = e.file_name().to_string_lossy().to_string();
        if !ipc::is_run_id(&id) || !ipc::run_is_live(&root, &id) {
            continue;
        }
        let Ok(dir) =
            firefleet_common::bounded::read_to_string(&root.join(&id).join(RUN_DIR_POINTER), 4096)
        else {
            continue;
        };
        let dir = PathBuf::from(dir.trim());
        let when = std::fs::metadata(dir.join(STATUS_JSON))
            .and_then(|m| m.modified())
            .unwrap_or(std::time::UNIX_EPOCH);
        if best.as_ref().is_none_or(|(t, _)| when > *t) {
            best = Some((when, dir));
        }
    }
    best.map(|(_, d)| d).context(
        "no running ipc run found (start one with `firefleet run`, or give its run directory)",
    )
}

/// What the view derives between two reads: ticks and sim seconds per wall second.
#[derive(Default)]
struct Rates {
    last: Option<(Instant, u64, f64)>,
    ticks_per_s: f64,
    realtime: f64,
}

impl Rates {
    fn update(&mut self, s: &RunStatus) {
        let now = Instant::now();
        if let Some((t, tick, sim)) = self.last {
            let dt = now.duration_since(t).as_secs_f64();
            if dt > 0.05 && s.tick >= tick {
                self.ticks_per_s = (s.tick - tick) as f64 / dt;
                self.realtime = (s.sim_time_s - sim) / dt;
            }
        }
        self.last = Some((now, s.tick, s.sim_time_s));
    }
}

fn state_style(state: &str) -> Style {
    match state {
        "running" => Style::default().fg(Color::Green),
        "failsafe" => Style::default().fg(Color::Yellow),
        "hung" => Style::default().fg(Color::Magenta),
        "down" => Style::default().fg(Color::Red),
        _ => Style::default().fg(Color::Cyan),
    }
}

fn draw(f: &mut ratatui::Frame, s: &RunStatus, r: &Rates, dir: &Path) {
    let [head, table, recent, help] = Layout::vertical([
        Constraint::Length(4),
        Constraint::Min(5),
        Constraint::Length(s.recent.len() as u16 + 2),
        Constraint::Length(1),
    ])
    .areas(f.area());
    let title = format!(
        " firefleet top — run {} · {} · seed {} · {} ",
        s.run_id,
        s.preset.as_deref().unwrap_or("scenario"),
        s.seed,
        s.task
    );
    let state = match s.end_reason {
        Some(e) => format!("ended: {}", e.name()),
        None => s.state.clone(),
    };
    let lines = vec![
        Line::from(vec![
            Span::styled(state, Style::default().add_modifier(Modifier::BOLD)),
            Span::raw(format!(
                "   sim {:.1} / {:.0} s   tick {}   {:.0} ticks/s   realtime {:.1}x   wall {:.1} s",
                s.sim_time_s, s.duration_s, s.tick, r.ticks_per_s, r.realtime, s.wall_s
            )),
        ]),
        Line::from(format!(
            "fire: {} cells burning, {} affected   supervisor pid {}   {}",
            s.burning_cells,
            s.affected_cells,
            s.supervisor_pid,
            dir.display()
        )),
    ];
    f.render_widget(
        Paragraph::new(lines).block(Block::default().borders(Borders::ALL).title(title)),
        head,
    );
    let rows = s.agents.iter().map(|a| {
        Row::new(vec![
            a.id.to_string(),
            a.pid.map(|p| p.to_string()).unwrap_or_else(|| "-".into()),
            a.state.clone(),
            a.incarnation.to_string(),
            a.restarts.to_string(),
            a.latency_us.to_string(),
            a.deadline_misses.to_string(),
            match (a.tank_cells, a.refilling) {
                (Some(t), true) => format!("{t:.0} refilling"),
                (Some(t), false) => format!("{t:.0}"),
                (None, _) => "-".into(),
            },
        ])
        .style(state_style(&a.state))
    });
    let widths = [
        Constraint::Length(5),
        Constraint::Length(9),
        Constraint::Length(11),
        Constraint::Length(5),
        Constraint::Length(9),
        Constraint::Length(12),
        Constraint::Length(8),
        Constraint::Length(8),
    ];
    f.render_widget(
        Table::new(rows, widths)
            .header(
                Row::new([
                    "id",
                    "pid",
                    "state",
                    "inc",
                    "restarts",
                    "latency_us",
                    "misses",
                    "tank",
                ])
                .style(Style::default().add_modifier(Modifier::BOLD)),
            )
            .block(Block::default().borders(Borders::ALL).title(" agents ")),
        table,
    );
    let recent_lines: Vec<Line> = s.recent.iter().map(|l| Line::from(l.as_str())).collect();
    f.render_widget(
        Paragraph::new(recent_lines).block(
            Block::default()
                .borders(Borders::ALL)
                .title(" recent events "),
        ),
        recent,
    );
    f.render_widget(
        Paragraph::new(if s.state == "finished" {
            "the run has ended, this is its last state; q, Esc or Ctrl-C: leave"
        } else {
            "q, Esc or Ctrl-C: leave (the run goes on)"
        }),
        help,
    );
}

/// Runs the view until the user leaves or the run ends.
pub fn run(dir: Option<PathBuf>) -> anyhow::Result<()> {
    let dir = match dir {
        Some(d) => d,
        None => newest_live_run()?,
    };
    let mut status = RunStatus::read(&dir).with_context(|| {
        format!(
            "{}: no live status (is it a running ipc run? in-process runs have none)",
            dir.display()
        )
    })?;
    if status.state == "finished" {
        bail!(
            "{}: the run has ended ({}); see its summary.json",
            dir.display(),
            end_words(status.end_reason)
        );
    }
    use std::io::IsTerminal;
    if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
        bail!(
            "firefleet top draws on a terminal, and this is not one; {} is the same state as JSON",
            dir.join(STATUS_JSON).display()
        );
    }
    let mut terminal = ratatui::try_init().context("starting the terminal view")?;
    let mut rates = Rates::default();
    let result = (|| -> anyhow::Result<()> {
        loop {
            if let Ok(s) = RunStatus::read(&dir) {
                status = s;
                rates.update(&status);
            }
            // Once the run has ended its last state stays on the screen until the user
            // leaves: the numbers a user watched for are the last ones.
            terminal.draw(|f| draw(f, &status, &rates, &dir))?;
            if event::poll(REFRESH)?
                && let Event::Key(k) = event::read()?
                && k.kind == KeyEventKind::Press
            {
                let ctrl_c =
                    k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                if ctrl_c || matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) {
                    return Ok(());
                }
            }
        }
    })();
    ratatui::restore();
    if status.end_reason.is_some() {
        crate::out!(
            "firefleet top: run {} ended: {}",
            status.run_id,
            end_words(status.end_reason)
        );
    }
    result
}

/// `fire-out`, `duration`, … (summary.json's words), or `unknown`.
fn end_words(e: Option<firefleet_common::rundir::EndReason>) -> String {
    e.map_or_else(|| "unknown".into(), |e| e.name())
}
