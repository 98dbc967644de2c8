//! A role on "another host": the TD3 role runs in its own iceoryx2 domain (a different
//! iceoryx2 prefix, as a second machine would have), linked to the run by two bridges over
//! Zenoh on loopback TCP. The lockstep run records exactly the steps of the same run with a
//! local TD3 process; the orchestrator sees the remote role join; when the run ends the
//! bridges and the remote role end by themselves. Killing the remote side's bridge mid-run is a
//! lost link: the deadline catches it and the fallback policy carries the run to its end.

use crate::common;

use copilot_protocol::frames::Role;
use copilot_runfile::recorder::{read_all, EventKind, RunFile};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const STEPS: u64 = 200;
const SEED: u64 = 11;

/// Kills and reaps a child the test did not see exit.
struct Reap(Option<Child>);

impl Reap {
    fn wait_exit(&mut self, within: Duration) -> std::process::ExitStatus {
        let mut c = self.0.take().expect("a child");
        let end = Instant::now() + within;
        loop {
            if let Some(st) = c.try_wait().unwrap() {
                return st;
            }
            if Instant::now() > end {
                let _ = c.kill();
                let _ = c.wait();
                panic!("a process did not exit within {within:?}");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Reap {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The stand-in launch file (scripted human, oracle TD3, wall blocker).
fn launch(dir: &Path) -> PathBuf {
    let role = |name: &str, args: &str| {
        format!(
            "[roles.{name}]\ncommand = [\"{{bin_dir}}/copilot\", \"role\", \"{name}\", \"--run\", \"{{run}}\", \"--seed\", \"{{seed}}\"{args}]\n"
        )
    };
    let text = [
        role("env", ", \"--env\", \"{env}\""),
        role("human", ", \"--mode\", \"scripted\""),
        role("td3", ", \"--policy\", \"oracle\""),
        role("blocker", ", \"--model\", \"wall\""),
    ]
    .concat();
    let p = dir.join("launch.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn run(dir: &Path, name: &str, tag: &str, extra: &[&str]) -> (RunFile, serde_json::Value) {
    let record = dir.join(format!("{tag}.run"));
    let json = dir.join(format!("{tag}.json"));
    let out = common::copilot()
        .args(["run", "--scheme", "co-fb", "--env", "invisible", "--quiet"])
        .args(["--steps", &STEPS.to_string(), "--seed", &SEED.to_string()])
        .arg("--launch")
        .arg(launch(dir))
        .args(["--run", name, "--record"])
        .arg(&record)
        .arg("--json")
        .arg(&json)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{tag}: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let doc = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (read_all(&record).unwrap(), doc)
}

/// A directory whose `config/iceoryx2.toml` gives its processes their own iceoryx2 prefix:
/// iceoryx2 reads `$PWD/config/iceoryx2.toml` first, so processes started there share no
/// service, node or shared memory with the test's.
fn remote_domain(dir: &Path) -> PathBuf {
    let remote = dir.join("remote");
    std::fs::create_dir_all(remote.join("config")).unwrap();
    std::fs::write(
        remote.join("config/iceoryx2.toml"),
        format!("[global]\nprefix = \"iox2r{}_\"\n", std::process::id()),
    )
    .unwrap();
    remote
}

/// Start a bridge and wait for its ready line; returns it and its locators.
fn start_bridge(cwd: &Path, args: &[&str], json: &Path) -> (Reap, String) {
    let mut child = common::bridge()
        .current_dir(cwd)
        .args(args)
        .arg("--json")
        .arg(json)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let line = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the bridge's ready line");
    assert!(line.starts_with("copilot-bridge ready:"), "{line}");
    let locators = line.rsplit(" locators ").next().unwrap_or("").to_string();
    (Reap(Some(child)), locators)
}

/// The remote side: a bridge (role side) and the TD3 role, both in their own iceoryx2 domain;
/// then the bridge on this side, connected to it.
fn remote_td3(dir: &Path, name: &str) -> (Reap, Reap, Reap) {
    let remote = remote_domain(dir);
    let (far, locators) = start_bridge(
        &remote,
        &[
            "--run",
            name,
            "--role",
            "td3",
            "--side",
            "role",
            "--listen",
            "tcp/127.0.0.1:0",
        ],
        &dir.join("far.json"),
    );
    let tcp = locators
        .split(',')
        .find(|l| l.starts_with("tcp/"))
        .expect("a TCP locator")
        .to_string();
    let td3 = Command::new(common::bin_dir().join("copilot"))
        .current_dir(&remote)
        .args(["role", "td3", "--run", name, "--seed", &SEED.to_string()])
        .args(["--policy", "oracle"])
        .spawn()
        .unwrap();
    let (near, _) = start_bridge(
        dir,
        &[
            "--run",
            name,
            "--role",
            "td3",
            "--side",
            "orchestrator",
            "--connect",
            &tcp,
        ],
        &dir.join("near.json"),
    );
    (far, Reap(Some(td3)), near)
}

fn bridge_report(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn a_td3_role_behind_two_bridges_records_the_local_runs_steps() {
    let dir = tempfile::tempdir().unwrap();
    let (local, _) = run(dir.path(), &common::run_name("bridge-local"), "local", &[]);

    let name = common::run_name("bridge-remote");
    let (mut far, mut td3, mut near) = remote_td3(dir.path(), &name);
    let (bridged, doc) = run(dir.path(), &name, "bridged", &["--remote", "td3"]);

    assert_eq!(bridged.damaged, None);
    assert_eq!(bridged.steps.len() as u64, STEPS);
    for (a, b) in bridged.steps.iter().zip(&local.steps) {
        assert_eq!(a.record, b.record, "step {} differs", b.record.step);
    }
    let s = bridged.summary.unwrap();
    assert_eq!(s.misses, [0; 3]);
    assert_eq!(s.malformed, [0; 3]);
    assert!(
        bridged
            .events
            .iter()
            .any(|e| e.role == Some(Role::Td3) && e.kind == EventKind::Joined),
        "{:?}",
        bridged.events
    );
    assert!(
        !bridged.header.commands.iter().any(|(r, _)| r == "td3"),
        "the remote role is not started here"
    );
    // TD3's stages now include two Zenoh hops each way.
    let stages = &doc["latency"]["stages"];
    assert!(
        stages
            .as_object()
            .unwrap()
            .keys()
            .any(|k| k.contains("td3")),
        "{stages}"
    );

    // The run is over: this side's bridge sees its orchestrator go, the far bridge sees this
    // one go, and the remote role ends with the far bridge (its orchestrator there).
    assert!(near.wait_exit(Duration::from_secs(20)).success());
    assert!(far.wait_exit(Duration::from_secs(20)).success());
    assert!(td3.wait_exit(Duration::from_secs(20)).success());
    let near_r = bridge_report(&dir.path().join("near.json"));
    let far_r = bridge_report(&dir.path().join("far.json"));
    assert_eq!(near_r["clock"]["same_kernel"], true, "{near_r}");
    assert_eq!(far_r["clock"]["same_kernel"], true, "{far_r}");
    let count = |r: &serde_json::Value, dir: &str, service: &str| {
        r["routes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["direction"] == dir && x["service"].as_str().unwrap().ends_with(service))
            .map(|x| {
                (
                    x["forwarded"].as_u64().unwrap(),
                    x["dropped"].as_u64().unwrap(),
                )
            })
            .unwrap_or_else(|| panic!("{dir} {service} in {r}"))
    };
    let (obs_out, _) = count(&near_r, "out", "env/observation");
    let (obs_in, obs_dropped) = count(&far_r, "in", "env/observation");
    let (td3_in, td3_dropped) = count(&near_r, "in", "td3/action");
    assert!(obs_out >= STEPS, "{near_r}");
    assert_eq!((obs_in, obs_dropped), (obs_out, 0), "{far_r}");
    assert!(td3_in >= STEPS && td3_dropped == 0, "{near_r}");
}

#[test]
fn a_lost_link_is_a_missed_deadline_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let name = common::run_name("bridge-lost");
    let (mut far, _td3, _near) = remote_td3(dir.path(), &name);
    let record = dir.path().join("lost.run");
    let mut orch = common::copilot()
        .args(["run", "--scheme", "co-fb", "--env", "invisible", "--quiet"])
        .args([
            "--steps",
            "1500",
            "--seed",
            &SEED.to_string(),
            "--rate",
            "100",
        ])
        .arg("--launch")
        .arg(launch(dir.path()))
        .args(["--run", &name, "--remote", "td3", "--record"])
        .arg(&record)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // Five seconds into the 15 s run (it starts within about two), cut the link on the far
    // side.
    std::thread::sleep(Duration::from_secs(5));
    assert!(orch.try_wait().unwrap().is_none(), "the run ended early");
    if let Some(c) = far.0.as_mut() {
        c.kill().unwrap();
    }
    let st = orch.wait().unwrap();
    assert!(st.success(), "the run failed after the link was lost");
    let f = read_all(&record).unwrap();
    let s = f.summary.expect("summary");
    assert_eq!(s.steps_run, 1500);
    assert!(s.misses[1] > 0, "TD3's deadline misses: {:?}", s.misses);
    assert!(
        f.events.iter().any(|e| e.role == Some(Role::Td3)
            && matches!(e.kind, EventKind::DeadlineMiss | EventKind::Fallback { .. })),
        "{:?}",
        f.events
    );
    assert!(s.degraded_steps > 0);
}
