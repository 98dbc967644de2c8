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
use iceoryx2::service::port_factory::{event, publish_subscribe};
use std::mem::MaybeUninit;

/// Blocks a subscriber holds: a streamed window of 1 s in 100 ms blocks, plus slack.
pub const BLOCK_BUFFER: usize = 16;

type BlockService = publish_subscribe::PortFactory<ipc::Service, [f32], EegBlockHeader>;

fn open_service(
    node: &IpcNode,
    run: &RunName,
    spec: &ServiceSpec,
) -> Result<BlockService, IpcError> {
    let name = run.service(spec);
    let sname = ServiceName::new(&name).map_err(|e| IpcError::Name {
        name: name.clone(),
        detail: format!("{e:?}"),
    })?;
    super::channel::open_with_retry(
        || format!("opening the EEG block service {name}"),
        || {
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
        },
    )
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
            .map_err(|e| IpcError::iox(format!("creating publisher on {name}"), e))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iox(format!("creating notifier on {name}"), e))?;
        Ok(BlockSender {
            name,
            publisher,
            notifier,
            _pubsub: pubsub,
            _event: ev,
        })
    }

    /// Loan a block of `len` values, let `fill` write every value in place, stamp the header's
    /// `sent_ns`, send and notify. Returns the stamp.
    pub fn send_with(
        &self,
        mut header: EegBlockHeader,
        len: usize,
        fill: impl FnOnce(&mut [MaybeUninit<f32>]),
    ) -> Result<u64, IpcError> {
        let mut sample = self.publisher.loan_slice_uninit(len).map_err(|e| {
            IpcError::iox(format!("loaning a {len}-value block on {}", self.name), e)
        })?;
        fill(sample.payload_mut());
        let t = super::clock::now_ns();
        header.header.sent_ns = t;
        *sample.user_header_mut() = header;
        // SAFETY: `fill` is handed the whole payload and must write every element; the one
        // caller (`write_interleaved`) writes each index exactly once.
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(|e| IpcError::iox(format!("sending on {}", self.name), e))?;
        self.notifier
            .notify()
            .map_err(|e| IpcError::iox(format!("notifying on {}", self.name), e))?;
        Ok(t)
    }

    /// Hand late subscribers the last block (see [`super::Sender::refresh`]).
    pub fn refresh(&self) -> Result<(), IpcError> {
        use iceoryx2::port::update_connections::UpdateConnections;
        self.publisher
            .update_connections()
            .map_err(|e| IpcError::iox(format!("updating connections on {}", self.name), e))
    }

    pub fn subscribers(&self) -> usize {
        self._pubsub.dynamic_config().number_of_subscribers()
    }
}

/// Write `channels x samples` of channel-major `src` (one trial's window, `src[c * stride +
/// first + s]`) into `dst` sample-major, the block layout. Every element of `dst` is written.
pub fn write_interleaved(
    dst: &mut [MaybeUninit<f32>],
    src: &[f32],
    channels: usize,
    stride: usize,
    first: usize,
) {
    let samples = dst.len() / channels.max(1);
    for s in 0..samples {
        for c in 0..channels {
            let v = src.get(c * stride + first + s).copied().unwrap_or(0.0);
            dst[s * channels + c].write(v);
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
        let listener = ev
            .listener_builder()
            .create()
            .map_err(|e| IpcError::iox(format!("creating listener on {name}"), e))?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(BLOCK_BUFFER)
            .create()
            .map_err(|e| IpcError::iox(format!("creating subscriber on {name}"), e))?;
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
                Err(e) => return Err(IpcError::iox(format!("receiving on {}", self.name), e)),
            }
        }
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
}

/// The default EEG service of a run.
pub const SERVICE: ServiceSpec = EEG;
