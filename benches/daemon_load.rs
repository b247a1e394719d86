//! The daemon on its virtual rig under the loads a rig PC sees: nothing,
//! busy loops on every core, a compressor at its hardest level (a compiler's
//! kind of load: CPU and memory bandwidth), heavy disk writes with fsync,
//! memory pressure, a second qemu guest under TCG emulation, and all of
//! them at once. Each load runs a short plan twice, the control thread at
//! normal priority (`daemon.realtime_priority = 0`) and at SCHED_FIFO 20,
//! in one run, so the two compare on the same machine at the same time.
//!
//! Printed per run: the command period's lateness (each 20 ms interval
//! between DriveCommand frames in the recording, less 20 ms: p50, p99,
//! max), the longest stall of the whole machine meanwhile (the test
//! support's per-CPU real-time watchers: every thread, the daemon's too,
//! was not run; no priority helps against it), whether the plan completed
//! or aborted and why, and the loop's own account of its late deadlines
//! (waiting for a CPU, busy, not runnable).
//!
//! Run: `cargo bench --bench daemon_load` (`DAEMON_LOAD_ONLY=busy,qemu`
//! picks loads by name; `DAEMON_LOAD_RUN_S=10` lengthens the runs;
//! `DAEMON_LOAD_OTHER=BINARY` runs another build of chainrig under each
//! load too, at its own defaults, for a before-and-after in one run).
//! Needs the privilege to grant SCHED_FIFO (root, or `ulimit -r 20`); the
//! qemu load needs scripts/vcan-run.sh's guest (it installs qemu on first
//! use).

#[path = "../tests/support/stalls.rs"]
#[allow(dead_code)]
mod stalls;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use chainrig::core::events::RigEvent;
use chainrig::core::frame::Direction;
use chainrig::io::mcap::{Item, RecordError, RecordingReader};

const EXE: &str = env!("CARGO_BIN_EXE_chainrig");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// A load: processes started before the daemon, killed after it.
struct Load {
    name: &'static str,
    what: &'static str,
    start: fn(&Path) -> Vec<Child>,
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A load's process, in a process group of its own, so that [`stop`] ends
/// it with everything it started (a guest's qemu under `timeout`, say).
fn spawn(cmd: &mut Command) -> Child {
    use std::os::unix::process::CommandExt;
    cmd.stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .expect("a load's process")
}

fn sh(script: &str) -> Child {
    spawn(Command::new("sh").arg("-c").arg(script))
}

fn busy(_: &Path) -> Vec<Child> {
    (0..2 * cores())
        .map(|_| sh("while :; do :; done"))
        .collect()
}

fn compressor(dir: &Path) -> Vec<Child> {
    // xz -9 on incompressible-ish data, one per core: a compiler's kind
    // of load, CPU-bound with a large working set.
    let input = dir.join("xz-input");
    if !input.exists() {
        let mut data = Vec::with_capacity(64 << 20);
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        while data.len() < 64 << 20 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            data.extend_from_slice(&(x % 4096).to_le_bytes());
        }
        std::fs::write(&input, data).unwrap();
    }
    (0..cores())
        .map(|_| {
            sh(&format!(
                "while :; do xz -9 -T1 -c {} > /dev/null; done",
                input.display()
            ))
        })
        .collect()
}

fn disk(dir: &Path) -> Vec<Child> {
    let f = dir.join("dd-out");
    vec![sh(&format!(
        "while :; do dd if=/dev/zero of={} bs=1M count=512 conv=fsync 2>/dev/null; done",
        f.display()
    ))]
}

fn memory(_: &Path) -> Vec<Child> {
    // Three quarters of what is available, touched page by page, again
    // and again: the kernel reclaims and compacts meanwhile.
    let avail_kb: u64 = std::fs::read_to_string("/proc/meminfo")
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("MemAvailable:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(1 << 20);
    let bytes = avail_kb * 1024 * 3 / 4;
    vec![spawn(Command::new("python3").arg("-c").arg(format!(
        "import mmap\nm = mmap.mmap(-1, {bytes})\nwhile True:\n    for i in range(0, {bytes}, 4096):\n        m[i] = (m[i] + 1) & 255\n"
    )))]
}

fn qemu(_: &Path) -> Vec<Child> {
    // A guest under TCG with a busy loop inside: md5sum of /dev/zero.
    let md5 = ["/usr/bin/md5sum", "/bin/md5sum"]
        .into_iter()
        .find(|p| Path::new(p).exists())
        .expect("md5sum");
    vec![spawn(
        Command::new(format!("{ROOT}/scripts/vcan-run.sh"))
            .args(["-t", "3600", md5, "/dev/zero"])
            .env("VCANVM_SMP", "2")
            .env("VCANVM_ACCEL", "tcg"),
    )]
}

fn all(dir: &Path) -> Vec<Child> {
    let mut v = busy(dir);
    v.extend(compressor(dir));
    v.extend(disk(dir));
    v.extend(memory(dir));
    v.extend(qemu(dir));
    v
}

fn none(_: &Path) -> Vec<Child> {
    Vec::new()
}

fn stop(children: Vec<Child>) {
    for mut c in children {
        // Looked up before the kill: once their parents die they are
        // reparented and can no longer be told apart.
        let kin = descendants(c.id() as i32);
        // SAFETY: kill(2) of the process group this child leads.
        unsafe { libc::kill(-(c.id() as i32), libc::SIGKILL) };
        for pid in kin {
            // SAFETY: kill(2) of a process this load started.
            unsafe { libc::kill(pid, libc::SIGKILL) };
        }
        let _ = c.wait();
    }
}

/// Every process descended from `root`, by /proc's parent links. A load's
/// children can leave its process group (`timeout`, which
/// scripts/vcan-run.sh runs qemu under, starts its command in a group of its
/// own), so killing the group alone left the qemu load running.
fn descendants(root: i32) -> Vec<i32> {
    let mut links: Vec<(i32, i32)> = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        // After the command's closing parenthesis: state, then the parent.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<i32>().ok());
        if let Some(ppid) = ppid {
            links.push((pid, ppid));
        }
    }
    let mut found = vec![root];
    let mut i = 0;
    while i < found.len() {
        let parent = found[i];
        found.extend(links.iter().filter(|l| l.1 == parent).map(|l| l.0));
        i += 1;
    }
    found.split_off(1)
}

/// A rig directory from `exe`'s `chainrig init`, with a plan of one
/// condition and two runs of `run_s`, and the priority asked for (left at
/// the build's default where its config has no such key).
fn rig_dir(exe: &str, base: &Path, name: &str, priority: Option<u8>, run_s: f64) -> PathBuf {
    let dir = base.join(name);
    let _ = std::fs::remove_dir_all(&dir);
    let st = Command::new(exe)
        .args(["init", dir.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "chainrig init");
    let cfg = dir.join("reference-rig.toml");
    let mut text = std::fs::read_to_string(&cfg).unwrap();
    let set = |text: &mut String, key: &str, value: &str| {
        let start = text
            .find(&format!("\n{key} = "))
            .unwrap_or_else(|| panic!("{key} in rig.toml"))
            + 1;
        let end = start + text[start..].find('\n').unwrap();
        text.replace_range(start..end, &format!("{key} = {value}"));
    };
    set(&mut text, "speeds_rpm", "[60.0]");
    set(&mut text, "torques_nm", "[5.0]");
    set(&mut text, "offsets_deg", "[0.0]");
    set(&mut text, "repeats", "2");
    set(&mut text, "run_length_s", &format!("{run_s}"));
    if let Some(p) = priority {
        set(&mut text, "realtime_priority", &p.to_string());
    }
    std::fs::write(&cfg, text).unwrap();
    dir
}

struct Outcome {
    commands: usize,
    late_ms: Vec<f64>,
    ending: String,
    account: String,
    /// The longest stall of the whole machine meanwhile (every thread, the
    /// daemon's too, was not run): what no priority can help.
    machine_stall_ms: f64,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn run(exe: &str, dir: &Path) -> Outcome {
    let data = dir.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let log = std::fs::File::create(dir.join("daemon.log")).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let t0 = chainrig::io::can::now_ns();
    let mut d = Command::new(exe)
        .args(["daemon", "--config"])
        .arg(dir.join("reference-rig.toml"))
        .args([
            "--virtual-rig",
            "--start",
            "--auto-confirm",
            "--exit-after-plan",
        ])
        .arg("--data-dir")
        .arg(&data)
        .args(["--listen", &format!("127.0.0.1:{port}")])
        .stdout(log.try_clone().unwrap())
        .stderr(log)
        .spawn()
        .unwrap();
    let end = Instant::now() + Duration::from_secs(600);
    while d.try_wait().unwrap().is_none() {
        assert!(Instant::now() < end, "the daemon did not end its plan");
        std::thread::sleep(Duration::from_millis(200));
    }
    let machine_stall_ms = stalls::StallWatch::get().longest_ms(t0, chainrig::io::can::now_ns());
    let text = std::fs::read_to_string(dir.join("daemon.log")).unwrap();
    let rec = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .expect("a recording");
    let mut sent = Vec::new();
    let mut ending = "no end recorded".to_string();
    RecordingReader::open(&rec)
        .unwrap()
        .read(1, |item| -> Result<(), RecordError> {
            match item {
                Item::Frame {
                    dir: Direction::Tx,
                    frame,
                    ..
                } if frame.id == 0x201 => sent.push(frame.timestamp_ns),
                Item::Json {
                    topic: "/rig/events",
                    data,
                    ..
                } => {
                    if let Ok(e) =
                        serde_json::from_slice::<chainrig::core::events::TimedEvent>(data)
                    {
                        match e.event {
                            RigEvent::Abort { cause, message } => {
                                ending = format!("aborted: {} ({message})", cause.as_str())
                            }
                            RigEvent::PlanEnd { completed: true } => ending = "completed".into(),
                            _ => {}
                        }
                    }
                }
                _ => {}
            }
            Ok(())
        })
        .unwrap();
    let mut late_ms: Vec<f64> = sent
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 * 1e-6 - 20.0)
        .collect();
    late_ms.sort_by(f64::total_cmp);
    // The loop's own account, which it logs as it exits.
    let timing: serde_json::Value = text
        .lines()
        .find_map(|l| l.split("control timing since the start: ").nth(1))
        .and_then(|j| serde_json::from_str(j).ok())
        .unwrap_or_default();
    let account = if timing.is_null() {
        "(this build keeps no such account)".to_string()
    } else {
        format!(
            "{} waiting for a CPU, {} busy, {} not runnable{}",
            timing["late_waiting_for_cpu"],
            timing["late_busy"],
            timing["late_not_runnable"],
            if text.contains("daemon.realtime_priority") && text.contains("refused") {
                " (SCHED_FIFO refused)"
            } else {
                ""
            }
        )
    };
    Outcome {
        commands: sent.len(),
        late_ms,
        ending,
        account,
        machine_stall_ms,
    }
}

fn main() {
    let run_s: f64 = std::env::var("DAEMON_LOAD_RUN_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5.0);
    let only: Option<Vec<String>> = std::env::var("DAEMON_LOAD_ONLY")
        .ok()
        .map(|v| v.split(',').map(str::to_string).collect());
    let other = std::env::var("DAEMON_LOAD_OTHER").ok();
    let base = PathBuf::from(ROOT).join("target/bench-daemon-load");
    std::fs::create_dir_all(&base).unwrap();
    let loads = [
        Load {
            name: "none",
            what: "nothing else running",
            start: none,
        },
        Load {
            name: "busy",
            what: "busy loops, two per core",
            start: busy,
        },
        Load {
            name: "xz",
            what: "xz -9, one per core",
            start: compressor,
        },
        Load {
            name: "disk",
            what: "512 MB writes with fsync, in a loop",
            start: disk,
        },
        Load {
            name: "memory",
            what: "3/4 of available memory touched in a loop",
            start: memory,
        },
        Load {
            name: "qemu",
            what: "a 2-vCPU TCG guest, busy",
            start: qemu,
        },
        Load {
            name: "all",
            what: "all of the above at once",
            start: all,
        },
    ];
    println!(
        "daemon_load: a plan of 2 runs of {run_s} s on the virtual rig per row; lateness of the 20 ms command period (ms)"
    );
    // The machine's own stalls, measured beside the daemon.
    stalls::StallWatch::get();
    println!(
        "{:<8} {:<9} {:>8} {:>8} {:>8} {:>8} {:>8}  {:<28} late deadlines",
        "load", "priority", "commands", "p50", "p99", "max", "machine", "plan"
    );
    for load in loads {
        if only
            .as_ref()
            .is_some_and(|o| !o.iter().any(|n| n == load.name))
        {
            continue;
        }
        let children = (load.start)(&base);
        // Let the load take hold (a guest boots, memory fills).
        std::thread::sleep(Duration::from_secs(if load.name == "none" { 0 } else { 8 }));
        let mut builds = vec![(EXE.to_string(), Some(0u8)), (EXE.to_string(), Some(20))];
        if let Some(other) = &other {
            builds.push((other.clone(), None));
        }
        for (exe, priority) in builds {
            let tag = priority.map_or("other".to_string(), |p| p.to_string());
            let dir = rig_dir(
                &exe,
                &base,
                &format!("{}-{tag}", load.name),
                priority,
                run_s,
            );
            let o = run(&exe, &dir);
            println!(
                "{:<8} {:<9} {:>8} {:>8.2} {:>8.2} {:>8.1} {:>8.1}  {:<28} {}",
                load.name,
                match priority {
                    Some(0) => "normal".to_string(),
                    Some(p) => format!("fifo {p}"),
                    None => "other".to_string(),
                },
                o.commands,
                percentile(&o.late_ms, 0.5),
                percentile(&o.late_ms, 0.99),
                o.late_ms.last().copied().unwrap_or(f64::NAN),
                o.machine_stall_ms,
                if o.ending.len() > 28 {
                    &o.ending[..28]
                } else {
                    &o.ending
                },
                o.account
            );
        }
        stop(children);
        println!("         ({})", load.what);
    }
}
