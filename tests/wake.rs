//! The bench's floors on every wake path (issue 15): they measure side by side, and they
//! stay robust — a stopped agent is a counted miss, SIGTERM ends every process cleanly, a
//! killed world takes its agents with it — and leave no process and no shared memory.
//!
//! Nothing here asserts a time: the machine is shared. Every floor runs under a watchdog
//! that kills its processes by pid.

use std::sync::mpsc;
use std::time::{Duration, Instant};

use firefleet_common::wake::Wake;
use firefleet_supervisor::floor::{self, FloorResult, FloorSpec, LivePids, Placement};

use crate::util::{TempDir, alive, run_with_watchdog, text};

fn exe() -> std::path::PathBuf {
    env!("CARGO_BIN_EXE_firefleet").into()
}

fn signal(pid: i32, sig: i32) {
    assert!(pid > 0);
    // SAFETY: kill with a specific pid: a floor child of this process, not yet reaped (the
    // floor run holds the pid list while it reaps).
    unsafe { libc::kill(pid, sig) };
}

/// A floor run on a thread, with the pids of its processes as they spawn.
struct FloorUnderTest {
    pids: LivePids,
    done: mpsc::Receiver<anyhow::Result<FloorResult>>,
    _scratch: TempDir,
}

impl FloorUnderTest {
    fn start(agents: usize, ticks: u64, wake: Wake) -> Self {
        let scratch = TempDir::new("floor");
        let pids: LivePids = Default::default();
        let (tx, done) = mpsc::channel();
        let (p, dir) = (pids.clone(), scratch.path().to_path_buf());
        let spec = FloorSpec {
            agents,
            ticks,
            wake,
            placement: Placement::None,
        };
        std::thread::spawn(move || {
            let _ = tx.send(floor::run(&exe(), spec, &dir, &p));
        });
        FloorUnderTest {
            pids,
            done,
            _scratch: scratch,
        }
    }

    /// The world's pid then the agents', once all have spawned and the world has had time
    /// to start its ticks.
    fn wait_for_processes(&self, n: usize) -> Vec<i32> {
        let t0 = Instant::now();
        loop {
            let p = self.pids.lock().unwrap().clone();
            if p.len() == n {
                std::thread::sleep(Duration::from_millis(500));
                return p;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "watchdog: only {} of {n} floor processes after 60 s",
                p.len()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The run's result; on the watchdog's expiry every process is SIGKILLed by pid.
    fn finish(self, timeout: Duration) -> anyhow::Result<FloorResult> {
        match self.done.recv_timeout(timeout) {
            Ok(r) => r,
            Err(_) => {
                for &pid in self.pids.lock().unwrap().iter() {
                    signal(pid, libc::SIGKILL);
                }
                panic!("watchdog: the floor run did not end within {timeout:?}");
            }
        }
    }
}

/// The iceoryx2 run id a floor world was started with (its `--run-id`).
fn run_id_of(pid: i32) -> String {
    let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap();
    let args: Vec<String> = cmd
        .split(|b| *b == 0)
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect();
    let i = args.iter().position(|a| a == "--run-id").unwrap();
    args[i + 1].clone()
}

fn assert_gone(pids: &[i32], run_id: &str) {
    for &pid in pids {
        assert!(!alive(pid), "floor process {pid} outlived its run");
    }
    assert!(
        crate::util::shm_files_of_run(run_id).is_empty(),
        "shared memory left: {:?}",
        crate::util::shm_files_of_run(run_id)
    );
}

#[test]
fn bench_measures_the_raw_floor_and_every_wake_path_side_by_side() {
    let dir = TempDir::new("bench-wake");
    let out = dir.join("b.json");
    let o = run_with_watchdog(
        &[
            "bench",
            "--agents",
            "2",
            "--ticks",
            "40",
            "--wake",
            "all",
            "--placement",
            "packed",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(300),
    );
    assert!(o.status.success(), "{}", text(&o));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let cols: Vec<&str> = j["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert_eq!(cols.len(), 2 * (1 + Wake::ALL.len()), "{cols:?}");
    let r = &j["results"][0];
    for c in &cols {
        let f = &r["floors"][c];
        let counted = f["tick_us"]["count"].as_u64().unwrap() + f["misses"].as_u64().unwrap();
        assert_eq!(counted, 40, "{c}: every tick measured or missed");
        assert_eq!(f["unclean_exits"], 0, "{c}");
        assert!(f["over_raw_p50"].as_f64().unwrap() > 0.0, "{c}");
    }
    assert_eq!(r["floors"]["raw"]["over_raw_p50"], 1.0);
    // The old contract holds: baseline_us is the datagram floor.
    assert_eq!(r["baseline_us"], r["floors"]["datagram"]["tick_us"]);
    assert!(r["tick_over_raw_p50"].as_f64().unwrap() > 0.0);
    let t = text(&o);
    assert!(
        t.contains("semaphore-adaptive@packed") && t.contains("firefleet tick"),
        "{t}"
    );
}

/// A stopped agent (SIGSTOP) is missed once per deadline, and answers again after SIGCONT;
/// then a SIGTERM to the world ends the floor with what it measured, every process exiting
/// by itself.
fn stopped_agent_then_sigterm(wake: Wake) {
    let f = FloorUnderTest::start(3, 10_000_000, wake);
    let pids = f.wait_for_processes(4);
    let run_id = run_id_of(pids[0]);
    signal(pids[2], libc::SIGSTOP);
    std::thread::sleep(floor::TICK_TIMEOUT + Duration::from_millis(700));
    signal(pids[2], libc::SIGCONT);
    std::thread::sleep(Duration::from_millis(300));
    signal(pids[0], libc::SIGTERM);
    let r = f.finish(Duration::from_secs(60)).unwrap();
    assert!(r.misses >= 1, "{wake}: the stopped agent was not missed");
    assert!(!r.hist.is_empty(), "{wake}: no tick measured");
    assert_eq!(
        r.unclean_exits, 0,
        "{wake}: a process did not exit by itself"
    );
    assert_gone(&pids, &run_id);
}

#[test]
fn semaphore_floor_misses_a_stopped_agent_resumes_it_and_stops_on_sigterm() {
    stopped_agent_then_sigterm(Wake::Semaphore);
}

#[test]
fn adaptive_semaphore_floor_misses_a_stopped_agent_resumes_it_and_stops_on_sigterm() {
    stopped_agent_then_sigterm(Wake::SemaphoreAdaptive);
}

#[test]
fn datagram_floor_misses_a_stopped_agent_resumes_it_and_stops_on_sigterm() {
    stopped_agent_then_sigterm(Wake::Datagram);
}

/// SIGTERM to every process at once (what the bench forwards on Ctrl-C): each leaves its
/// wait — a `sem_wait` returns EINTR to the handler-installed process — and exits cleanly.
#[test]
fn sigterm_to_every_floor_process_ends_each_cleanly_on_every_blocking_path() {
    for wake in [Wake::Semaphore, Wake::SemaphoreSpin, Wake::DatagramDirect] {
        let f = FloorUnderTest::start(4, 10_000_000, wake);
        let pids = f.wait_for_processes(5);
        let run_id = run_id_of(pids[0]);
        for &pid in pids.iter().rev() {
            signal(pid, libc::SIGTERM);
        }
        let r = f.finish(Duration::from_secs(60)).unwrap();
        assert_eq!(
            r.unclean_exits, 0,
            "{wake}: a process did not exit by itself"
        );
        assert_gone(&pids, &run_id);
    }
}

/// A SIGKILLed world leaves agents asleep in `sem_wait` with nobody to wake them: the floor
/// run notices (the world's pipe closes without "done"), kills them by pid, reaps them and
/// removes the run's shared memory.
#[test]
fn a_killed_semaphore_world_takes_its_sleeping_agents_with_it() {
    let f = FloorUnderTest::start(4, 10_000_000, Wake::Semaphore);
    let pids = f.wait_for_processes(5);
    let run_id = run_id_of(pids[0]);
    signal(pids[0], libc::SIGKILL);
    let r = f.finish(Duration::from_secs(60));
    assert!(
        r.is_err(),
        "a floor whose world was killed reported a result"
    );
    assert_gone(&pids, &run_id);
}
