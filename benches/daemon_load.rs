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
//! max), whether the plan completed or aborted and why, and the loop's own
//! account of its late deadlines (waiting for a CPU, busy, not runnable).
//!
//! Run: `cargo bench --bench daemon_load` (`DAEMON_LOAD_ONLY=busy,qemu`
//! picks loads by name; `DAEMON_LOAD_RUN_S=10` lengthens the runs). Needs
//! the privilege to grant SCHED_FIFO (root, or `ulimit -r 20`); the qemu
//! load needs scripts/vcan-run.sh's guest (it installs qemu on first use).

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

fn sh(script: &str) -> Child {
    Command::new("sh")
        .arg("-c")
        .arg(script)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("sh")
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
    vec![
        Command::new("python3")
            .arg("-c")
            .arg(format!(
                "import mmap\nm = mmap.mmap(-1, {bytes})\nwhile True:\n    for i in range(0, {bytes}, 4096):\n        m[i] = (m[i] + 1) & 255\n"
            ))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("python3"),
    ]
}

fn qemu(_: &Path) -> Vec<Child> {
    // A guest under TCG with a busy loop inside: md5sum of /dev/zero.
    let md5 = ["/usr/bin/md5sum", "/bin/md5sum"]
        .into_iter()
        .find(|p| Path::new(p).exists())
        .expect("md5sum");
    vec![
        Command::new(format!("{ROOT}/scripts/vcan-run.sh"))
            .args(["-t", "3600", md5, "/dev/zero"])
            .env("VCANVM_SMP", "2")
            .env("VCANVM_ACCEL", "tcg")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("scripts/vcan-run.sh"),
    ]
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
        // The shell loops and the guest: their process groups would be
        // better, but a kill of the parent and a wait does for these.
        let _ = Command::new("pkill")
            .args(["-KILL", "-P", &c.id().to_string()])
            .status();
        let _ = c.kill();
        let _ = c.wait();
    }
}

/// A rig directory from `chainrig init`, with a plan of one condition and
/// two runs of `run_s`, and the priority asked for.
fn rig_dir(base: &Path, name: &str, priority: u8, run_s: f64) -> PathBuf {
    let dir = base.join(name);
    let _ = std::fs::remove_dir_all(&dir);
    let st = Command::new(EXE)
        .args(["init", dir.to_str().unwrap()])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "chainrig init");
    let cfg = dir.join("rig.toml");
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
    set(&mut text, "realtime_priority", &priority.to_string());
    std::fs::write(&cfg, text).unwrap();
    dir
}

struct Outcome {
    commands: usize,
    late_ms: Vec<f64>,
    ending: String,
    account: String,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn run(dir: &Path) -> Outcome {
    let data = dir.join("data");
    std::fs::create_dir_all(&data).unwrap();
    let log = std::fs::File::create(dir.join("daemon.log")).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut d = Command::new(EXE)
        .args(["daemon", "--config"])
        .arg(dir.join("rig.toml"))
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
    let account = format!(
        "{} waiting for a CPU, {} busy, {} not runnable{}",
        timing["late_waiting_for_cpu"],
        timing["late_busy"],
        timing["late_not_runnable"],
        if text.contains("daemon.realtime_priority") && text.contains("refused") {
            " (SCHED_FIFO refused)"
        } else {
            ""
        }
    );
    Outcome {
        commands: sent.len(),
        late_ms,
        ending,
        account,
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
    println!(
        "{:<8} {:<9} {:>8} {:>8} {:>8} {:>8}  {:<28} late deadlines",
        "load", "priority", "commands", "p50", "p99", "max", "plan"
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
        for priority in [0u8, 20] {
            let dir = rig_dir(&base, &format!("{}-{priority}", load.name), priority, run_s);
            let o = run(&dir);
            println!(
                "{:<8} {:<9} {:>8} {:>8.2} {:>8.2} {:>8.1}  {:<28} {}",
                load.name,
                if priority == 0 {
                    "normal".to_string()
                } else {
                    format!("fifo {priority}")
                },
                o.commands,
                percentile(&o.late_ms, 0.5),
                percentile(&o.late_ms, 0.99),
                o.late_ms.last().copied().unwrap_or(f64::NAN),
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
