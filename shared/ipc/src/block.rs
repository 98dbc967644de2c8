//! The EEG block service: a slice service (`[f32]` payload, [`EegBlockHeader`] user header)
//! paired with an event service, like every frame service. Publishing writes header and samples
//! into the loaned shared-memory sample in place; receiving hands out the sample where it lies.
//! Nothing is serialised or copied on the way (`copilot_protocol::eeg`).

use super::channel::IpcNode;
use super::IpcError;
use copilot_protocol::eeg::EegBlockHeader;
use copilot_protocol::services::{qos, RunName, ServiceSpec, EEG};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use std::mem::MaybeUninit;

/// Blocks a subscriber holds: a streamed window of 1 s in 100 ms blocks, plus slack.
pub const BLOCK_BUFFER: usize = 16;

type BlockService = publish_subscribe::PortFactory<ipc::Service, [f32], EegBlockHeader>;
type UninitBlock = SampleMutUninit<ipc::Service, [MaybeUninit<f32>], EegBlockHeader>;

fn open_service(
    node: &IpcNode,
    run: &RunName,
    spec: &ServiceSpec,
) -> Result<BlockService, IpcError> {
    let name = run.service(spec);
    let sname = super::channel::service_name(&name)?;
    super::channel::open_with_retry("EEG block", &name, || {
        node.service_builder(&sname)
            .publish_subscribe::<[f32]>()
            .user_header::<EegBlockHeader>()
            .history_size(qos::HISTORY)
            .subscriber_max_buffer_size(BLOCK_BUFFER)
            .max_publishers(qos::MAX_PUBLISHERS)
            .max_subscribers(qos::MAX_SUBSCRIBERS)
            .max_nodes(qos::MAX_NODES)
            .enable_safe_overflow(qos::SAFE_OVERFLOW)
            .open_or_create()
    })
}

/// Publishes EEG blocks of up to `max_len` values and wakes the listeners.
pub struct BlockSender {
    name: String,
    publisher: Publisher<ipc::Service, [f32], EegBlockHeader>,
    notifier: Notifier<ipc::Service>,
    _pubsub: BlockService,
    _event: event::PortFactory<ipc::Service>,
}

impl BlockSender {
    /// Open the service of `spec` (default [`EEG`]) with a publisher for blocks of at most
    /// `max_len` f32 values (channels x samples).
    pub fn open(
        node: &IpcNode,
        run: &RunName,
        spec: &ServiceSpec,
        max_len: usize,
    ) -> Result<BlockSender, IpcError> {
        let name = run.service(spec);
        let pubsub = open_service(node, run, spec)?;
        let ev = super::channel::open_event(node, &name)?;
        let publisher = pubsub
            .publisher_builder()
            .initial_max_slice_len(max_len)
            .create()
            .map_err(|e| IpcError::Port {
                port: "publisher",
                service: name.clone(),
                source: e.into(),
            })?;
        let notifier = ev.notifier_builder().create().map_err(|e| IpcError::Port {
            port: "notifier",
            service: name.clone(),
            source: e.into(),
        })?;
        Ok(BlockSender {
            name,
            publisher,
            notifier,
            _pubsub: pubsub,
            _event: ev,
        })
    }

    /// Loan a block of `len` values, zero it, let `fill` write the values in place, stamp the
    /// header's `sent_ns`, send and notify. Returns the stamp. A value `fill` leaves alone is
    /// sent as 0.0; [`BlockSender::send_from_fn`] writes each value once, without the zeroing.
    pub fn send_with(
        &self,
        header: EegBlockHeader,
        len: usize,
        fill: impl FnOnce(&mut [f32]),
    ) -> Result<u64, IpcError> {
        let mut sample = self.loan(len)?.write_from_fn(|_| 0.0);
        fill(sample.payload_mut());
        self.stamp_and_send(sample, header)
    }

    /// Loan a block of `len` values, set value `i` to `value(i)` for every `i` in `0..len`
    /// (iceoryx2's safe slice writer: no value is left unwritten), stamp the header's
    /// `sent_ns`, send and notify. Returns the stamp.
    pub fn send_from_fn(
        &self,
        header: EegBlockHeader,
        len: usize,
        value: impl FnMut(usize) -> f32,
    ) -> Result<u64, IpcError> {
        let sample = self.loan(len)?.write_from_fn(value);
        self.stamp_and_send(sample, header)
    }

    fn loan(&self, len: usize) -> Result<UninitBlock, IpcError> {
        self.publisher
            .loan_slice_uninit(len)
            .map_err(|e| IpcError::Loan {
                what: format!("a {len}-value block"),
                service: self.name.clone(),
                source: e.into(),
            })
    }

    fn stamp_and_send(
        &self,
        mut sample: SampleMut<ipc::Service, [f32], EegBlockHeader>,
        mut header: EegBlockHeader,
    ) -> Result<u64, IpcError> {
        let t = super::clock::now_ns();
        header.header.sent_ns = t;
        *sample.user_header_mut() = header;
        sample.send().map_err(|e| IpcError::Send {
            service: self.name.clone(),
            source: e.into(),
        })?;
        self.notifier.notify().map_err(|e| IpcError::Notify {
            service: self.name.clone(),
            source: e.into(),
        })?;
        Ok(t)
    }

    /// Hand late subscribers the last block (see [`super::Sender::refresh`]).
    pub fn refresh(&self) -> Result<(), IpcError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(|e| IpcError::UpdateConnections {
                service: self.name.clone(),
                source: e.into(),
            })
    }

    pub fn subscribers(&self) -> usize {
        self._pubsub.dynamic_config().number_of_subscribers()
    }
}

/// Write `channels x samples` of channel-major `src` (one trial's window, `src[c * stride +
/// first + s]`) into `dst` sample-major, the block layout. Every element of `dst` is written
/// (0.0 where `src` has no value).
pub fn write_interleaved(
    dst: &mut [f32],
    src: &[f32],
    channels: usize,
    stride: usize,
    first: usize,
) {
    let samples = dst.len() / channels.max(1);
    for s in 0..samples {
        for c in 0..channels {
            let v = src.get(c * stride + first + s).copied().unwrap_or(0.0);
            if let Some(d) = dst.get_mut(s * channels + c) {
                *d = v;
            }
        }
    }
}

/// Receives EEG blocks; its listener is created before its subscriber (no missed wake-up).
pub struct BlockReceiver {
    name: String,
    listener: Listener<ipc::Service>,
    subscriber: Subscriber<ipc::Service, [f32], EegBlockHeader>,
    _pubsub: BlockService,
    _event: event::PortFactory<ipc::Service>,
}

impl BlockReceiver {
    pub fn open(
        node: &IpcNode,
        run: &RunName,
        spec: &ServiceSpec,
    ) -> Result<BlockReceiver, IpcError> {
        let name = run.service(spec);
        let pubsub = open_service(node, run, spec)?;
        let ev = super::channel::open_event(node, &name)?;
        let listener = ev.listener_builder().create().map_err(|e| IpcError::Port {
            port: "listener",
            service: name.clone(),
            source: e.into(),
        })?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(BLOCK_BUFFER)
            .create()
            .map_err(|e| IpcError::Port {
                port: "subscriber",
                service: name.clone(),
                source: e.into(),
            })?;
        Ok(BlockReceiver {
            name,
            listener,
            subscriber,
            _pubsub: pubsub,
            _event: ev,
        })
    }

    /// Hand every buffered block, oldest first, to `f` where it lies in shared memory.
    pub fn drain(&self, mut f: impl FnMut(&EegBlockHeader, &[f32])) -> Result<usize, IpcError> {
        let mut n = 0;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    f(sample.user_header(), sample.payload());
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => {
                    return Err(IpcError::Receive {
                        service: self.name.clone(),
                        source: e.into(),
                    })
                }
            }
        }
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
}

/// The default EEG service of a run.
pub const SERVICE: ServiceSpec = EEG;

#[cfg(test)]
mod tests {
    use super::*;
    use copilot_protocol::frames::Role;
    use std::sync::atomic::{AtomicU32, Ordering};

    fn run_name(test: &str) -> RunName {
        static N: AtomicU32 = AtomicU32::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        RunName::new(&format!("block-{test}-{}-{n}", std::process::id())).unwrap()
    }

    fn header(run: &RunName, len: usize) -> EegBlockHeader {
        let samples = u32::try_from(len).unwrap();
        EegBlockHeader::new(run.run_id(), 1, 0, 160.0, 1, samples, 0, None, None)
    }

    fn received(rx: &BlockReceiver) -> Vec<Vec<f32>> {
        let mut got = Vec::new();
        rx.drain(|_, v| got.push(v.to_vec())).unwrap();
        got
    }

    #[test]
    fn a_partial_writer_sends_zeros_not_uninitialised_memory() {
        let run = run_name("partial");
        let node = super::super::open_node(&run, Role::Eeg).unwrap();
        let tx = BlockSender::open(&node, &run, &SERVICE, 64).unwrap();
        let rx = BlockReceiver::open(&node, &run, &SERVICE).unwrap();
        // First a block of non-zero values, so that a reused chunk would show old values.
        tx.send_from_fn(header(&run, 64), 64, |i| i as f32 + 1.0)
            .unwrap();
        // Writes only the first 3 of 64 values, and the fill of `send_from_fn` every one.
        tx.send_with(header(&run, 64), 64, |dst| {
            for (i, d) in dst.iter_mut().take(3).enumerate() {
                *d = 10.0 + i as f32;
            }
        })
        .unwrap();
        tx.send_with(header(&run, 64), 64, |_| {}).unwrap();
        let got = received(&rx);
        assert_eq!(got.len(), 3, "{got:?}");
        let ramp: Vec<f32> = (0..64).map(|i| i as f32 + 1.0).collect();
        assert_eq!(got[0], ramp);
        let mut partial = vec![0.0; 64];
        partial[..3].copy_from_slice(&[10.0, 11.0, 12.0]);
        assert_eq!(got[1], partial);
        assert_eq!(got[2], vec![0.0; 64]);
    }

    #[test]
    fn a_block_longer_than_the_publisher_allows_is_a_loan_error_with_its_source() {
        let run = run_name("long");
        let node = super::super::open_node(&run, Role::Eeg).unwrap();
        let tx = BlockSender::open(&node, &run, &SERVICE, 4).unwrap();
        let e = tx.send_with(header(&run, 1000), 1000, |_| {}).unwrap_err();
        assert!(matches!(e, IpcError::Loan { .. }), "{e:?}");
        let message = e.to_string();
        assert!(
            message.starts_with("loaning a 1000-value block on copilot/"),
            "{message}"
        );
        let source = std::error::Error::source(&e).map(|s| s.to_string());
        assert!(
            source
                .as_deref()
                .is_some_and(|s| s.contains("ExceedsMaxLoanSize")),
            "{source:?}"
        );
    }

    #[test]
    fn interleaving_writes_every_value_and_zero_past_the_source() {
        // Two channels of three samples, channel-major, stride 3.
        let src = [1.0, 2.0, 3.0, 10.0, 20.0, 30.0];
        let mut dst = [f32::NAN; 6];
        write_interleaved(&mut dst, &src, 2, 3, 0);
        assert_eq!(dst, [1.0, 10.0, 2.0, 20.0, 3.0, 30.0]);
        // A source that ends early: the values past its end are 0.0.
        let mut dst = [f32::NAN; 6];
        write_interleaved(&mut dst, &src[..4], 2, 3, 0);
        assert_eq!(dst, [1.0, 10.0, 2.0, 0.0, 3.0, 0.0]);
    }
}
