//! `copilot role eeg --source lsl`: the EEG source fed by a live Lab Streaming Layer stream
//! instead of a recording (feature `lsl`).
//!
//! The process resolves the stream by name, opens an inlet and re-publishes what it pulls as
//! EEG blocks on `eeg/block`, exactly as the amplifier delivered it:
//!
//! - every block holds `--block-samples` samples of all the stream's channels, sample-major (an
//!   LSL sample is one value per channel, the block layout of docs/PROTOCOL.md), values as
//!   pulled as f32 (a float32 stream passes bit for bit; other numeric formats are converted by
//!   liblsl);
//! - `first_sample` counts the samples pulled since the inlet opened (the first block starts
//!   at 0, the next at `--block-samples`, ...); `fs` is the stream's nominal rate;
//! - a live stream has no trial windows, so **every block sets `WINDOW_END`**: the online human
//!   decodes the newest window of its ring buffer at every block (one decision per block);
//!   `GIVES_INPUT` is never set, `intent` and `trial` are unknown (255, `0xFFFFFFFF`) and
//!   `answers_ns`/`received_ns` are 0;
//! - `step` is the newest step of the run's state (`env/state`) seen when the block is
//!   published, 0 before any state arrived (a source started without an environment);
//! - a partial block is never published: samples still short of a block when the process stops
//!   are dropped.
//!
//! The process waits inside liblsl's blocking pull (timeout [`PULL_TIMEOUT_S`]), so an idle
//! stream costs no CPU; the role's `--wait` strategy does not apply. On every idle timeout it
//! hands late subscribers the last block, and it ends on SIGINT/SIGTERM or when the orchestrator
//! of its run is gone. A stream lost for good (an outlet without a source id that went away) is
//! an error naming the stream.
//!
//! # liblsl
//!
//! liblsl is loaded at run time (`libloading`) through the dozen C functions used here ([`ffi`]),
//! not linked through the `lsl` crate: `lsl-sys` 0.1.1, its only release, builds the liblsl
//! 1.13.1 it bundles from C++ source with cmake, and that source's bundled Boost does not
//! compile against glibc >= 2.34 (`PTHREAD_STACK_MIN` is no longer a constant: "missing binary
//! operator before token (" in `boost/thread/pthread/thread_data.hpp`, Debian 12). Loading the
//! library also keeps the feature's build free of cmake and a C++ compile. The library is found
//! in this order ([`find_library`]): `--liblsl PATH`; `$PYLSL_LIB` (pylsl's own variable); the
//! system's `liblsl.so` / `liblsl.so.2` (a liblsl package, `LD_LIBRARY_PATH`); the
//! `liblsl.so` of the pinned venv's `pylsl==1.18.6` wheel (`$COPILOT_VENV`, else
//! `~/.cache/copilot/venv`; scripts/setup_venv.sh installs it). The C ABI used here has been
//! stable since liblsl 1.0; the version loaded is logged.

use anyhow::{bail, Context, Result};
use copilot_ipc::block::BlockSender;
use copilot_ipc::{self as ipc, now_ns, signals, OrchestratorWatch, Receiver, RoleArgs};
use copilot_protocol::eeg::{flags, EegBlockHeader, MAX_BLOCK_SAMPLES, MAX_CHANNELS};
use copilot_protocol::frames::{Role, StateFrame};
use copilot_protocol::services;
use std::ffi::{CStr, CString};
use std::path::{Path, PathBuf};

/// How long one blocking pull waits for a sample before the loop checks for shutdown and
/// refreshes its publisher: the 10 ms idle refresh of every publisher (docs/PROTOCOL.md).
pub const PULL_TIMEOUT_S: f64 = 0.010;

/// Seconds of data the inlet buffers while the process is behind (liblsl's default). Were the
/// process ever this far behind, liblsl would drop the oldest samples and `first_sample`, which
/// counts the samples pulled, would no longer be the outlet's sample index.
const INLET_BUFFER_S: i32 = 360;

/// What the live source needs besides the role's arguments.
#[derive(Debug, Clone)]
pub struct LiveArgs {
    /// The LSL stream's name (`name` in its stream info).
    pub stream: String,
    /// How long to look for the stream, in seconds.
    pub resolve_timeout_s: f64,
    /// Samples per channel in each published block.
    pub block_samples: u32,
    /// liblsl to load instead of searching for one.
    pub liblsl: Option<PathBuf>,
}

/// The C API of liblsl (lsl_c.h) this module calls, resolved from a loaded library.
pub mod ffi {
    use std::os::raw::{c_char, c_int, c_uint};

    pub type StreamInfo = *mut std::ffi::c_void;
    pub type InletHandle = *mut std::ffi::c_void;

    /// `lsl_channel_format_t`.
    pub const CFT_UNDEFINED: c_uint = 0;
    pub const CFT_STRING: c_uint = 3;
    /// `lsl_error_code_t`: the stream source is lost.
    pub const LOST_ERROR: i32 = -2;

    /// The functions, copied out of the library, which [`Lib`] keeps loaded.
    pub struct Api {
        pub library_version: unsafe extern "C" fn() -> i32,
        pub resolve_byprop: unsafe extern "C" fn(
            buffer: *mut StreamInfo,
            buffer_elements: u32,
            prop: *const c_char,
            value: *const c_char,
            minimum: i32,
            timeout: f64,
        ) -> i32,
        pub destroy_streaminfo: unsafe extern "C" fn(info: StreamInfo),
        pub get_channel_count: unsafe extern "C" fn(info: StreamInfo) -> i32,
        pub get_nominal_srate: unsafe extern "C" fn(info: StreamInfo) -> f64,
        pub get_channel_format: unsafe extern "C" fn(info: StreamInfo) -> c_uint,
        pub get_source_id: unsafe extern "C" fn(info: StreamInfo) -> *const c_char,
        pub create_inlet: unsafe extern "C" fn(
            info: StreamInfo,
            max_buflen: i32,
            max_chunklen: i32,
            recover: i32,
        ) -> InletHandle,
        pub destroy_inlet: unsafe extern "C" fn(inlet: InletHandle),
        pub open_stream: unsafe extern "C" fn(inlet: InletHandle, timeout: f64, ec: *mut i32),
        pub pull_sample_f: unsafe extern "C" fn(
            inlet: InletHandle,
            buffer: *mut f32,
            buffer_elements: i32,
            timeout: f64,
            ec: *mut i32,
        ) -> f64,
    }

    /// A loaded liblsl and its functions. The functions are valid while `_lib` lives.
    /// Why liblsl could not be used: not loadable, or a symbol of lsl_c.h missing.
    #[derive(Debug, thiserror::Error)]
    pub enum LoadError {
        #[error("{0}")]
        Open(libloading::Error),
        #[error("{name}: {source}")]
        Symbol {
            name: &'static str,
            source: libloading::Error,
        },
    }

    pub struct Lib {
        pub api: Api,
        pub path: String,
        _lib: libloading::Library,
    }

    impl Lib {
        /// Load `name` (a path, or a file name the dynamic loader searches for).
        pub fn load(name: &std::ffi::OsStr) -> Result<Lib, LoadError> {
            // SAFETY: loading a shared library runs its initialisers; liblsl's only set up its
            // own globals. The symbols below are declared with lsl_c.h's signatures.
            unsafe {
                let lib = libloading::Library::new(name).map_err(LoadError::Open)?;
                macro_rules! sym {
                    ($name:literal) => {
                        *lib.get(concat!($name, "\0").as_bytes()).map_err(|source| {
                            LoadError::Symbol {
                                name: $name,
                                source,
                            }
                        })?
                    };
                }
                let api = Api {
                    library_version: sym!("lsl_library_version"),
                    resolve_byprop: sym!("lsl_resolve_byprop"),
                    destroy_streaminfo: sym!("lsl_destroy_streaminfo"),
                    get_channel_count: sym!("lsl_get_channel_count"),
                    get_nominal_srate: sym!("lsl_get_nominal_srate"),
                    get_channel_format: sym!("lsl_get_channel_format"),
                    get_source_id: sym!("lsl_get_source_id"),
                    create_inlet: sym!("lsl_create_inlet"),
                    destroy_inlet: sym!("lsl_destroy_inlet"),
                    open_stream: sym!("lsl_open_stream"),
                    pull_sample_f: sym!("lsl_pull_sample_f"),
                };
                Ok(Lib {
                    api,
                    path: name.to_string_lossy().into_owned(),
                    _lib: lib,
                })
            }
        }
    }

    /// liblsl's name of an error code.
    pub fn error_name(ec: c_int) -> &'static str {
        match ec {
            -1 => "timeout",
            -2 => "stream lost",
            -3 => "bad argument",
            -4 => "internal error",
            _ => "unknown error",
        }
    }
}

/// Where liblsl may be, in the order tried (module docs, "liblsl").
pub fn library_candidates(explicit: Option<&Path>) -> Vec<PathBuf> {
    if let Some(p) = explicit {
        return vec![p.to_path_buf()];
    }
    let mut out = Vec::new();
    if let Some(p) = std::env::var_os("PYLSL_LIB") {
        out.push(PathBuf::from(p));
    }
    out.push(PathBuf::from("liblsl.so"));
    out.push(PathBuf::from("liblsl.so.2"));
    let venv = std::env::var_os("COPILOT_VENV")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/copilot/venv")));
    if let Some(lib) = venv.map(|v| v.join("lib")) {
        let mut site: Vec<PathBuf> = std::fs::read_dir(&lib)
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.file_name()
                    .and_then(|n| n.to_str())
                    .is_some_and(|n| n.starts_with("python3"))
            })
            .map(|p| p.join("site-packages/pylsl/lib/liblsl.so"))
            .filter(|p| p.exists())
            .collect();
        site.sort();
        out.extend(site);
    }
    out
}

/// Load the first liblsl of [`library_candidates`] that loads and has every function used.
pub fn find_library(explicit: Option<&Path>) -> Result<ffi::Lib> {
    let mut tried = Vec::new();
    for c in library_candidates(explicit) {
        match ffi::Lib::load(c.as_os_str()) {
            Ok(lib) => return Ok(lib),
            Err(e) => tried.push(format!("{}: {e}", c.display())),
        }
    }
    bail!(
        "no usable liblsl (tried {}): install pylsl==1.18.6 in the venv (scripts/setup_venv.sh \
         puts it in ${{COPILOT_VENV:-~/.cache/copilot/venv}}), install liblsl, or pass \
         --liblsl PATH (or set PYLSL_LIB)",
        tried.join("; ")
    )
}

/// An opened LSL inlet of a numeric stream whose shape fits an EEG block.
pub struct Inlet {
    lib: ffi::Lib,
    inlet: ffi::InletHandle,
    name: String,
    channels: u16,
    fs: f64,
}

impl Drop for Inlet {
    fn drop(&mut self) {
        // SAFETY: `inlet` came from lsl_create_inlet of this library, which is still loaded,
        // and is destroyed once.
        unsafe { (self.lib.api.destroy_inlet)(self.inlet) }
    }
}

/// Resolved stream infos, destroyed on drop.
struct Infos<'a> {
    api: &'a ffi::Api,
    infos: Vec<ffi::StreamInfo>,
}

impl Drop for Infos<'_> {
    fn drop(&mut self) {
        for &i in &self.infos {
            // SAFETY: each came from lsl_resolve_byprop and is destroyed once.
            unsafe { (self.api.destroy_streaminfo)(i) }
        }
    }
}

impl Inlet {
    /// Resolve the stream named `name` (waiting at most `timeout_s`) and open an inlet on it.
    pub fn resolve(lib: ffi::Lib, name: &str, timeout_s: f64) -> Result<Inlet> {
        if !(timeout_s.is_finite() && timeout_s > 0.0) {
            bail!("--resolve-timeout-s {timeout_s}: give a positive number of seconds");
        }
        let prop = c"name";
        let value = CString::new(name)
            .with_context(|| format!("stream name {name:?}: it must not contain a NUL byte"))?;
        let api = &lib.api;
        let mut buf: Vec<ffi::StreamInfo> = vec![std::ptr::null_mut(); 64];
        // SAFETY: `buf` has room for the 64 infos announced; the strings are NUL-terminated
        // and outlive the call.
        let n = unsafe {
            (api.resolve_byprop)(
                buf.as_mut_ptr(),
                buf.len() as u32,
                prop.as_ptr(),
                value.as_ptr(),
                1,
                timeout_s,
            )
        };
        if n < 0 {
            bail!(
                "resolving the LSL stream named {name:?}: liblsl says {} ({n})",
                ffi::error_name(n)
            );
        }
        buf.truncate((n as usize).min(64));
        let infos = Infos { api, infos: buf };
        let Some(&info) = infos.infos.first() else {
            bail!(
                "no LSL stream named {name:?} found within {timeout_s} s: start its outlet first \
                 (e.g. scripts/peers/lsl_outlet.py --name {name} ...), check the name (it is \
                 case-sensitive) and that LSL's multicast/broadcast discovery reaches this \
                 machine (or list the outlet's host in KnownPeers of an lsl_api.cfg); \
                 --resolve-timeout-s waits longer"
            );
        };
        // SAFETY (this block): `info` is a valid stream info until `infos` drops; the strings
        // liblsl returns live as long as it.
        let (format, n_channels, fs, source_id) = unsafe {
            let sid = (api.get_source_id)(info);
            (
                (api.get_channel_format)(info),
                (api.get_channel_count)(info),
                (api.get_nominal_srate)(info),
                if sid.is_null() {
                    String::new()
                } else {
                    CStr::from_ptr(sid).to_string_lossy().into_owned()
                },
            )
        };
        if infos.infos.len() > 1 {
            tracing::warn!(stream = %name, found = infos.infos.len(), chosen = %source_id,
                "several LSL streams have this name: using the first one found");
        }
        if format == ffi::CFT_STRING || format == ffi::CFT_UNDEFINED || format > 7 {
            bail!(
                "LSL stream {name:?} has channel format {format} (3 = string): an EEG block \
                 needs a numeric stream (float32 passes bit for bit); pick the amplifier's \
                 signal stream, not a marker stream"
            );
        }
        let channels = u16::try_from(n_channels)
            .ok()
            .filter(|&c| c > 0 && c <= MAX_CHANNELS)
            .with_context(|| {
                format!(
                    "LSL stream {name:?} has {n_channels} channels: an EEG block carries 1 to \
                     {MAX_CHANNELS}; stream fewer channels from the outlet"
                )
            })?;
        if !(fs.is_finite() && fs > 0.0 && fs <= 1e6) {
            bail!(
                "LSL stream {name:?} has nominal rate {fs} Hz: an EEG block needs a regular \
                 rate in (0, 1e6] Hz (an irregular-rate stream, rate 0, has none); set the \
                 outlet's nominal_srate"
            );
        }
        // SAFETY: `info` is valid; the inlet copies what it needs of it.
        let handle = unsafe { (api.create_inlet)(info, INLET_BUFFER_S, 0, 1) };
        drop(infos);
        if handle.is_null() {
            bail!("creating an inlet on the LSL stream {name:?} failed (liblsl returned none)");
        }
        let inlet = Inlet {
            lib,
            inlet: handle,
            name: name.to_string(),
            channels,
            fs,
        };
        let mut ec = 0i32;
        // SAFETY: a valid inlet and a valid error-code slot.
        unsafe { (inlet.lib.api.open_stream)(inlet.inlet, timeout_s, &mut ec) };
        if ec != 0 {
            bail!(
                "subscribing to the LSL stream {name:?} within {timeout_s} s: liblsl says {} \
                 ({ec}); a firewall blocking the outlet's TCP port does this",
                ffi::error_name(ec)
            );
        }
        // SAFETY: no arguments.
        let version = unsafe { (inlet.lib.api.library_version)() };
        tracing::info!(stream = %name, channels, fs, format, liblsl = %inlet.lib.path,
            version, "LSL inlet open");
        Ok(inlet)
    }

    pub fn channels(&self) -> u16 {
        self.channels
    }

    /// The stream's nominal sampling rate, Hz.
    pub fn fs(&self) -> f64 {
        self.fs
    }

    /// Pull the next sample into `buf` (resized to the channel count), waiting at most
    /// `timeout_s`; false when none came.
    pub fn pull(&self, buf: &mut Vec<f32>, timeout_s: f64) -> Result<bool> {
        let c = usize::from(self.channels);
        buf.resize(c, 0.0);
        let mut ec = 0i32;
        // SAFETY: `buf` holds `channels` values, the count the inlet's stream has.
        let ts = unsafe {
            (self.lib.api.pull_sample_f)(
                self.inlet,
                buf.as_mut_ptr(),
                i32::from(self.channels),
                timeout_s,
                &mut ec,
            )
        };
        match ec {
            0 => Ok(ts != 0.0), // liblsl: time stamp 0.0 = no sample within the timeout
            -1 => Ok(false),
            ffi::LOST_ERROR => bail!(
                "the LSL stream {:?} is lost and cannot be recovered (its outlet ended and has \
                 no source id): restart the outlet, then this process",
                self.name
            ),
            e => bail!(
                "pulling from the LSL stream {:?}: liblsl says {} ({e})",
                self.name,
                ffi::error_name(e)
            ),
        }
    }
}

/// Gathers pulled samples into blocks of `samples x channels` values, sample-major, and numbers
/// them: the block starting at stream sample `first_sample`.
#[derive(Debug)]
pub struct BlockAssembler {
    channels: usize,
    samples: usize,
    buf: Vec<f32>,
    filled: usize,
    next_first: u64,
}

impl BlockAssembler {
    pub fn new(channels: usize, samples: usize) -> BlockAssembler {
        BlockAssembler {
            channels,
            samples,
            buf: Vec::with_capacity(channels * samples),
            filled: 0,
            next_first: 0,
        }
    }

    /// Append one sample (`channels` values; extra values are ignored, missing ones are 0).
    /// Returns the finished block and the index of its first sample when this sample
    /// completes one.
    pub fn push(&mut self, sample: &[f32]) -> Option<(u64, &[f32])> {
        if self.filled == self.samples {
            // The previous call handed out a full block: start the next one.
            self.buf.clear();
            self.filled = 0;
        }
        self.buf
            .extend((0..self.channels).map(|c| sample.get(c).copied().unwrap_or(0.0)));
        self.filled += 1;
        if self.filled < self.samples {
            return None;
        }
        let first = self.next_first;
        self.next_first = self.next_first.saturating_add(self.samples as u64);
        Some((first, &self.buf))
    }
}

/// Runs the live source until SIGINT/SIGTERM (or the orchestrator's end).
pub fn run(role: &RoleArgs, live: &LiveArgs) -> Result<()> {
    ipc::init_role_process();
    let run_id = role.run.run_id();
    let samples = live.block_samples;
    if samples == 0 || samples > MAX_BLOCK_SAMPLES {
        bail!("--block-samples {samples}: a block carries 1 to {MAX_BLOCK_SAMPLES} samples");
    }
    let lib = find_library(live.liblsl.as_deref())?;
    let inlet = Inlet::resolve(lib, &live.stream, live.resolve_timeout_s)?;
    let channels = inlet.channels();
    let n = samples as usize;
    let len = usize::from(channels) * n;
    let node = ipc::open_node(&role.run, Role::Eeg)?;
    let state = Receiver::<StateFrame>::open(&node, &role.run, &services::STATE)?;
    let tx = BlockSender::open(&node, &role.run, &services::EEG, len)?;
    let mut asm = BlockAssembler::new(usize::from(channels), n);
    let mut sample = Vec::with_capacity(usize::from(channels));
    let mut watch = OrchestratorWatch::new(&role.run);
    let mut step = 0u64;
    let mut published = 0u64;
    tracing::info!(run = %role.run, stream = %live.stream, channels, samples, "serving");
    loop {
        if signals::shutdown_requested() {
            tracing::info!(published, "shutting down");
            return Ok(());
        }
        if !inlet.pull(&mut sample, PULL_TIMEOUT_S)? {
            tx.refresh()?;
            if watch.orphaned(now_ns()) {
                tracing::info!("the orchestrator is gone: shutting down");
                return Ok(());
            }
            continue;
        }
        let Some((first_sample, block)) = asm.push(&sample) else {
            continue;
        };
        // The step of the newest valid state of the run, if an environment publishes one.
        state.drain(|f: StateFrame| {
            if f.full_state(run_id).is_ok() {
                step = f.header.step;
            }
        })?;
        state.consume_events()?;
        let h = EegBlockHeader::new(
            run_id,
            step,
            first_sample,
            inlet.fs(),
            channels,
            samples,
            flags::WINDOW_END,
            None,
            None,
        );
        tx.send_from_fn(h, len, |i| block.get(i).copied().unwrap_or(0.0))
            .with_context(|| format!("publishing the block at sample {first_sample}"))?;
        published += 1;
        if watch.orphaned(now_ns()) {
            tracing::info!("the orchestrator is gone: shutting down");
            return Ok(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_contiguous_sample_major_and_exactly_full() {
        let mut a = BlockAssembler::new(2, 3);
        let mut out = Vec::new();
        for s in 0..10u32 {
            let v = [s as f32, -(s as f32)];
            if let Some((first, b)) = a.push(&v) {
                out.push((first, b.to_vec()));
            }
        }
        assert_eq!(
            out.len(),
            3,
            "10 samples make 3 blocks of 3, one sample left over"
        );
        for (k, (first, b)) in out.iter().enumerate() {
            assert_eq!(*first, 3 * k as u64);
            let want: Vec<f32> = (0..3)
                .flat_map(|i| {
                    let s = (*first + i) as f32;
                    [s, -s]
                })
                .collect();
            assert_eq!(b, &want);
        }
    }

    #[test]
    fn a_short_sample_is_padded_and_a_long_one_cut() {
        let mut a = BlockAssembler::new(3, 1);
        assert_eq!(
            a.push(&[1.0]).map(|(f, b)| (f, b.to_vec())),
            Some((0, vec![1.0, 0.0, 0.0]))
        );
        assert_eq!(
            a.push(&[1.0, 2.0, 3.0, 4.0]).map(|(f, b)| (f, b.to_vec())),
            Some((1, vec![1.0, 2.0, 3.0]))
        );
    }
}
