//! The live EEG source (`copilot role eeg --source lsl`, feature `lsl`) against a real Lab
//! Streaming Layer outlet: scripts/peers/lsl_outlet.py (pylsl==1.18.6, the pinned venv) replays
//! EEGMMIDB S001 run 4, the source pulls it and publishes EEG blocks on `eeg/block`, and this
//! test subscribes to them. The samples that arrive are the project's EDF reader's values bit
//! for bit, in the reader's channel order, in blocks of exactly `--block-samples` samples whose
//! `first_sample` is contiguous from 0.
//!
//! Needs the pinned virtual environment (scripts/test.sh creates it at
//! ${COPILOT_VENV:-$HOME/.cache/copilot/venv}); COPILOT_SKIP_PY=1 skips these tests.

use crate::common;

use copilot_eeg_files::{edf, eegmmidb};
use copilot_ipc::block::BlockReceiver;
use copilot_protocol::frames::Role;
use copilot_protocol::services::{self, RunName};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Samples per channel of each block the source publishes.
const BLOCK: usize = 16;
/// Samples the outlet streams (and the test compares): 8 s of the run, 80 blocks.
const K: usize = 1280;
/// The outlet streams at twice the file's rate: 20 blocks/s, so the 16 blocks a subscriber
/// buffers are 0.8 s of slack for this test's process.
const SPEED: &str = "2";

/// A child process killed and reaped on every exit path of the test; its stderr goes to a
/// file that failure messages quote.
struct Proc {
    name: &'static str,
    child: Child,
    log: PathBuf,
}

impl Proc {
    fn spawn(name: &'static str, mut cmd: Command, dir: &Path) -> Proc {
        let log = dir.join(format!("{name}.log"));
        let err = File::create(&log).expect("creating a log file");
        let out = err.try_clone().expect("cloning the log file");
        let child = cmd
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {name} ({cmd:?}): {e}"));
        Proc { name, child, log }
    }

    fn log(&self) -> String {
        format!(
            "--- {} log ({}) ---\n{}",
            self.name,
            self.log.display(),
            std::fs::read_to_string(&self.log).unwrap_or_default()
        )
    }

    /// Fails the test with both logs when the process exited.
    fn check_running(&mut self, other: &Proc) {
        if let Ok(Some(st)) = self.child.try_wait() {
            panic!(
                "{} exited early ({st})\n{}\n{}",
                self.name,
                self.log(),
                other.log()
            );
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The venv's python with pylsl==1.18.6 importable, or None when skipped.
fn python() -> Option<PathBuf> {
    if copilot_testkit::skipped("LSL source tests") {
        return None;
    }
    let py = copilot_testkit::python_path();
    let ok = Command::new(&py)
        .args([
            "-c",
            "import pylsl, importlib.metadata as m; assert m.version('pylsl') == '1.18.6'",
        ])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        ok,
        "{} has no pylsl==1.18.6: run scripts/test.sh (it creates the venv), set COPILOT_VENV, \
         or COPILOT_SKIP_PY=1 to skip",
        py.display()
    );
    Some(py)
}

/// The liblsl of the venv's pylsl (the outlet's): the source loads the same library.
fn liblsl(py: &Path) -> PathBuf {
    let out = Command::new(py)
        .args(["-c", "import pylsl.lib as l; print(l.lib._name)"])
        .output()
        .expect("asking pylsl for its liblsl");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
}

fn edf_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("data/eegmmidb/S001/S001R04.edf")
}

/// The run's EEG in microvolts as the project's reader computes it: sample-major
/// (`[sample * channels + channel]`), the reader's channels (its signals in file order, no
/// annotation signal). Checked against the reader's own trials (`eegmmidb::run_from_bytes`):
/// same channels, and its first trial's window is these values.
fn reader_samples() -> (Vec<String>, f64, Vec<f32>) {
    let path = edf_path();
    let bytes = std::fs::read(&path).expect("reading the EDF run");
    let f = edf::parse(&bytes, &path).expect("parsing the EDF run");
    let eeg: Vec<usize> = (0..f.signals.len())
        .filter(|&s| !f.signals[s].annotation)
        .collect();
    let n = f.n_samples(eeg[0]);
    let c = eeg.len();
    let mut x = vec![0f32; n * c];
    for (k, &s) in eeg.iter().enumerate() {
        let scale = f.signals[s].to_microvolts().unwrap_or(1.0);
        for i in 0..n {
            x[i * c + k] = (f.physical(s, i).expect("sample in the data") * scale) as f32;
        }
    }
    let fs = f.fs(eeg[0]).expect("rate");
    let labels: Vec<String> = eeg
        .iter()
        .map(|&s| eegmmidb::clean_label(&f.signals[s].label))
        .collect();

    let trials = eegmmidb::run_from_bytes(&bytes, false, &eegmmidb::Options::default(), &path)
        .expect("the reader's trials");
    assert_eq!(trials.channels, labels, "the reader's channel order");
    assert_eq!(trials.fs, fs);
    let onset = f
        .annotations
        .iter()
        .find(|a| eegmmidb::class_of(&a.text, false).is_some())
        .expect("a T1/T2 annotation")
        .onset;
    let start = (onset * fs).round() as usize;
    let len = trials.n_samples;
    for k in 0..c {
        for i in 0..len {
            let want = trials.data[k * len + i];
            let got = x[(start + i) * c + k];
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "trial 0, channel {k}, sample {i}"
            );
        }
    }
    (labels, fs, x)
}

#[test]
fn lsl_stream_of_s001_arrives_as_the_readers_samples_bit_for_bit() {
    let Some(py) = python() else { return };
    copilot_ipc::init();
    let (labels, fs, want) = reader_samples();
    let channels = labels.len();
    let dir = tempfile::tempdir().expect("temp dir");
    let run = common::run_name("lsl");
    let stream = format!("copilot-test-{run}");
    let run_name = RunName::new(&run).expect("run name");
    let run_id = run_name.run_id();

    // Subscribe before the source exists: no block can be published before this receiver.
    let node = copilot_ipc::open_node(&run_name, Role::Human).expect("node");
    let rx = BlockReceiver::open(&node, &run_name, &services::EEG).expect("block receiver");

    let mut outlet_cmd = Command::new(&py);
    outlet_cmd
        .arg(common_repo().join("scripts/peers/lsl_outlet.py"))
        .arg("--edf")
        .arg(edf_path())
        .args(["--name", &stream, "--chunk", "8", "--speed", SPEED])
        .args(["--max-samples", &K.to_string()])
        .args(["--wait-consumer-s", "120", "--linger-s", "120"]);
    let mut outlet = Proc::spawn("outlet", outlet_cmd, dir.path());

    let mut eeg_cmd = common::copilot();
    eeg_cmd
        .args(["role", "eeg", "--source", "lsl", "--stream", &stream])
        .arg("--liblsl")
        .arg(liblsl(&py))
        .args(["--run", &run, "--block-samples", &BLOCK.to_string()])
        .args(["--resolve-timeout-s", "60"]);
    let mut eeg = Proc::spawn("eeg", eeg_cmd, dir.path());

    let mut blocks: Vec<(u64, Vec<f32>)> = Vec::new();
    let mut bad: Vec<String> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(120);
    while blocks.len() * BLOCK < K {
        assert!(
            Instant::now() < deadline,
            "{} of {K} samples within 120 s\n{}\n{}",
            blocks.len() * BLOCK,
            eeg.log(),
            outlet.log()
        );
        rx.listener()
            .timed_wait(|_| {}, Duration::from_millis(200))
            .expect("waiting on the block listener");
        rx.drain(|hdr, samples| match hdr.check(run_id, samples.len()) {
            Ok(info) => {
                if info.channels != channels
                    || info.samples != BLOCK
                    || info.fs != fs
                    || !info.window_end
                    || info.gives_input
                    || info.intent.is_some()
                    || info.trial.is_some()
                    || info.step != 0
                    || hdr.header.answers_ns != 0
                {
                    bad.push(format!("{info:?}"));
                }
                blocks.push((info.first_sample, samples.to_vec()));
            }
            Err(e) => bad.push(format!("{e:?}")),
        })
        .expect("draining the block subscriber");
        assert!(bad.is_empty(), "bad blocks: {bad:?}");
        eeg.check_running(&outlet);
        outlet.check_running(&eeg);
    }

    // Contiguous from sample 0, every sample bit for bit the reader's.
    for (k, (first, b)) in blocks.iter().enumerate() {
        assert_eq!(*first, (k * BLOCK) as u64, "block {k}: first_sample");
        assert_eq!(b.len(), BLOCK * channels, "block {k}: length");
        let at = k * BLOCK * channels;
        for (j, (got, exp)) in b.iter().zip(&want[at..at + b.len()]).enumerate() {
            assert_eq!(
                got.to_bits(),
                exp.to_bits(),
                "block {k}, sample {}, channel {} ({}): {got} != {exp}",
                k * BLOCK + j / channels,
                j % channels,
                labels[j % channels]
            );
        }
    }
    assert_eq!(blocks.len() * BLOCK, K);

    // SIGTERM ends the source cleanly.
    let pid = eeg.child.id().to_string();
    let st = Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .expect("running kill");
    assert!(st.success());
    let t = Instant::now();
    let status = loop {
        if let Some(st) = eeg.child.try_wait().expect("waiting for the source") {
            break st;
        }
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "the source ignored SIGTERM for 10 s\n{}",
            eeg.log()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status}\n{}", eeg.log());
}

#[test]
fn a_missing_stream_is_an_error_naming_it() {
    // No Python needed, but the same switch as the other LSL test keeps COPILOT_SKIP_PY runs
    // free of LSL network traffic.
    if copilot_testkit::skipped("LSL source tests") {
        return;
    }
    let run = common::run_name("lsl-missing");
    let stream = format!("copilot-test-absent-{run}");
    let out = common::copilot()
        .args(["role", "eeg", "--source", "lsl", "--stream", &stream])
        .args(["--run", &run, "--resolve-timeout-s", "0.5"])
        .output()
        .expect("running copilot role eeg");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains(&format!("no LSL stream named \"{stream}\"")),
        "{err}"
    );
}

fn common_repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}
