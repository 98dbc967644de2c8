//! A publish-subscribe service paired with an event service of the same name.

use super::{clock::now_ns, IpcError};
use copilot_protocol::frames::{self, Frame, Role};
use copilot_protocol::services::{qos, RunName, ServiceSpec};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

pub type IpcNode = Node<ipc::Service>;

/// The node of `role` in `run`, named `copilot/<run>/<role>` (visible in `Node::list`).
pub fn open_node(run: &RunName, role: Role) -> Result<IpcNode, IpcError> {
    open_named_node(&run.node_name(role))
}

/// A node of another name (a bridge's second thread), with the same settings.
pub fn open_named_node(name: &str) -> Result<IpcNode, IpcError> {
    let name = name.to_string();
    let node_name = NodeName::new(&name).map_err(|e| IpcError::name(&name, e))?;
    node_builder()?
        .name(&node_name)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Node {
            name,
            source: e.into(),
        })
}

/// The one way to build an iceoryx2 node here: the user's namespace
/// ([`crate::namespace::config`]) and iceoryx2's signal handling off (the project's own handler
/// sees SIGINT/SIGTERM).
#[allow(clippy::disallowed_methods)]
pub fn node_builder() -> Result<NodeBuilder, IpcError> {
    Ok(NodeBuilder::new()
        .config(crate::namespace::config()?)
        .signal_handling_mode(SignalHandlingMode::Disabled))
}

pub(crate) fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::name(name, e))
}

/// Attempts of `open_or_create` before its error is final.
const OPEN_ATTEMPTS: u32 = 25;
/// Pause between attempts: 25 x 2 ms bounds the retries of a lasting error at 50 ms.
const OPEN_RETRY_PAUSE: std::time::Duration = std::time::Duration::from_millis(2);

/// `open_or_create` again after a failure. Processes that start together race in it: an
/// opener can find a service that another process is still creating and fail (`DoesNotExist`,
/// seen with every process on one CPU under SCHED_FIFO, where the creator gets no CPU while the
/// others retry). The race ends as soon as the creator finishes, so a short retry loop turns it
/// into a delay; a lasting error (wrong QoS, permissions) still comes back, 50 ms later.
/// `kind` and `name` say which service (the error's [`IpcError::Service`]).
pub(crate) fn open_with_retry<F, E>(
    kind: &'static str,
    name: &str,
    mut open: impl FnMut() -> Result<F, E>,
) -> Result<F, IpcError>
where
    E: std::error::Error + Send + Sync + 'static,
{
    let mut attempt = 1;
    loop {
        match open() {
            Ok(f) => return Ok(f),
            Err(e) if attempt >= OPEN_ATTEMPTS => {
                return Err(IpcError::Service {
                    kind,
                    name: name.to_string(),
                    source: e.into(),
                })
            }
            Err(e) => {
                tracing::debug!(attempt, error = %e, "opening the {kind} service {name}: retrying");
                attempt += 1;
                std::thread::sleep(OPEN_RETRY_PAUSE);
            }
        }
    }
}

fn open_pubsub<T: Frame>(
    node: &IpcNode,
    name: &str,
) -> Result<publish_subscribe::PortFactory<ipc::Service, T, ()>, IpcError> {
    let sname = service_name(name)?;
    open_with_retry("publish-subscribe", name, || {
        node.service_builder(&sname)
            .publish_subscribe::<T>()
            .history_size(qos::HISTORY)
            .subscriber_max_buffer_size(qos::SUBSCRIBER_BUFFER)
            .max_publishers(qos::MAX_PUBLISHERS)
            .max_subscribers(qos::MAX_SUBSCRIBERS)
            .max_nodes(qos::MAX_NODES)
            .enable_safe_overflow(qos::SAFE_OVERFLOW)
            .open_or_create()
    })
}

pub(crate) fn open_event(
    node: &IpcNode,
    name: &str,
) -> Result<event::PortFactory<ipc::Service>, IpcError> {
    let sname = service_name(name)?;
    open_with_retry("event", name, || {
        node.service_builder(&sname)
            .event()
            .max_notifiers(qos::MAX_NOTIFIERS)
            .max_listeners(qos::MAX_LISTENERS)
            .event_id_max_value(qos::EVENT_ID_MAX_VALUE)
            .max_nodes(qos::MAX_NODES)
            .open_or_create()
    })
}

/// The frame types that travel on a [`Sender`] or [`Receiver`] (every frame of
/// `copilot_protocol::frames`; sealed).
///
/// Why a trait of its own: iceoryx2's port code is generic, and a generic `open` compiled it
/// again, with its TOML config code, in every crate that opened a port: most of each role
/// crate's release build (docs/BENCHMARKS.md, "Fresh machine"). Each frame type's impl below is
/// not generic, so that code is compiled once, here, and the ports behind [`Sender`] and
/// [`Receiver`] are trait objects whose methods (and drop) are compiled here too.
pub trait Channel: Frame + sealed::Sealed {
    #[doc(hidden)]
    fn open_sender(node: &IpcNode, name: String) -> Result<Sender<Self>, IpcError>;
    #[doc(hidden)]
    fn open_receiver(node: &IpcNode, name: String) -> Result<Receiver<Self>, IpcError>;
    #[doc(hidden)]
    fn hold(node: &IpcNode, name: &str) -> Result<ServiceHold<Self>, IpcError>;
}

mod sealed {
    pub trait Sealed {}
}

macro_rules! channels {
    ($($t:ty),* $(,)?) => {$(
        impl sealed::Sealed for $t {}
        impl Channel for $t {
            fn open_sender(node: &IpcNode, name: String) -> Result<Sender<Self>, IpcError> {
                open_sender::<$t>(node, name)
            }
            fn open_receiver(node: &IpcNode, name: String) -> Result<Receiver<Self>, IpcError> {
                open_receiver::<$t>(node, name)
            }
            fn hold(node: &IpcNode, name: &str) -> Result<ServiceHold<Self>, IpcError> {
                hold_service::<$t>(node, name)
            }
        }
    )*};
}

channels!(
    frames::StateFrame,
    frames::ObservationFrame,
    frames::HumanFrame,
    frames::Td3Frame,
    frames::BlockerFrame,
    frames::ActionFrame,
    frames::SnapshotFrame,
    frames::TelemetryFrame,
);

/// A service pair kept open without ports, so that it exists before any role process starts.
pub struct ServiceHold<T: Channel> {
    _services: Box<dyn std::any::Any>,
    _frame: std::marker::PhantomData<fn() -> T>,
}

/// Create (or open) the publish-subscribe and event service of `spec` and keep them open.
/// The orchestrator creates every service this way before it starts a role, so the roles only
/// ever open existing services (and `open_with_retry` covers agents started by someone else).
pub fn hold<T: Channel>(
    node: &IpcNode,
    run: &RunName,
    spec: &ServiceSpec,
) -> Result<ServiceHold<T>, IpcError> {
    T::hold(node, &run.service(spec))
}

fn hold_service<T: Channel>(node: &IpcNode, name: &str) -> Result<ServiceHold<T>, IpcError> {
    let services = (open_pubsub::<T>(node, name)?, open_event(node, name)?);
    Ok(ServiceHold {
        _services: Box::new(services),
        _frame: std::marker::PhantomData,
    })
}

/// A fingerprint of a service's subscriber set (a sum of mixed ids, order-free) and its size.
fn subscriber_set<T: Frame>(
    pubsub: &publish_subscribe::PortFactory<ipc::Service, T, ()>,
) -> (u128, usize) {
    let mut set = (0u128, 0usize);
    pubsub.dynamic_config().list_subscribers(|d| {
        let id = d.subscriber_id.value();
        let mixed = u128::from(copilot_protocol::seed::mix64(id as u64))
            ^ (u128::from(copilot_protocol::seed::mix64((id >> 64) as u64)) << 64);
        set.0 = set.0.wrapping_add(mixed);
        set.1 += 1;
        CallbackProgression::Continue
    });
    set
}

/// Publishes frames of one service and wakes its listeners.
pub struct Sender<T: Channel> {
    name: String,
    ports: Box<dyn SenderPorts<T>>,
}

/// What a [`Sender`] does with its iceoryx2 ports (see [`Channel`] for why a trait object).
trait SenderPorts<T> {
    fn refresh(&self, name: &str) -> Result<bool, IpcError>;
    fn forward(&self, name: &str, frame: T) -> Result<(), IpcError>;
    fn subscribers(&self) -> usize;
}

struct SenderOf<T: Frame> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    /// The subscriber set last seen (a fingerprint of their ids, and how many there were).
    known_subscribers: std::cell::Cell<(u128, usize)>,
    pubsub: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _event: event::PortFactory<ipc::Service>,
}

fn open_sender<T: Channel>(node: &IpcNode, name: String) -> Result<Sender<T>, IpcError> {
    let pubsub = open_pubsub::<T>(node, &name)?;
    let ev = open_event(node, &name)?;
    let publisher = pubsub
        .publisher_builder()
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
    let ports = SenderOf {
        publisher,
        notifier,
        // Unknown at first: the first refresh always updates the connections, which also
        // hands a subscriber that missed this publisher's first sample (iceoryx2 0.10 can
        // drop the first sample of a publisher created after its subscriber, #923) the
        // history.
        known_subscribers: std::cell::Cell::new((u128::MAX, usize::MAX)),
        pubsub,
        _event: ev,
    };
    Ok(Sender {
        name,
        ports: Box::new(ports),
    })
}

impl<T: Frame> SenderPorts<T> for SenderOf<T> {
    fn refresh(&self, name: &str) -> Result<bool, IpcError> {
        let now = subscriber_set(&self.pubsub);
        let before = self.known_subscribers.replace(now);
        if now == before {
            return Ok(false);
        }
        self.publisher
            .update_connections()
            .map_err(|e| IpcError::UpdateConnections {
                service: name.to_string(),
                source: e.into(),
            })?;
        self.notifier.notify().map_err(|e| IpcError::Notify {
            service: name.to_string(),
            source: e.into(),
        })?;
        Ok(true)
    }

    fn forward(&self, name: &str, frame: T) -> Result<(), IpcError> {
        let sample = self.publisher.loan_uninit().map_err(|e| IpcError::Loan {
            what: "a sample".into(),
            service: name.to_string(),
            source: e.into(),
        })?;
        sample
            .write_payload(frame)
            .send()
            .map_err(|e| IpcError::Send {
                service: name.to_string(),
                source: e.into(),
            })?;
        self.notifier.notify().map_err(|e| IpcError::Notify {
            service: name.to_string(),
            source: e.into(),
        })?;
        Ok(())
    }

    fn subscribers(&self) -> usize {
        self.pubsub.dynamic_config().number_of_subscribers()
    }
}

impl<T: Channel> Sender<T> {
    /// iceoryx2 delivers the history to a late subscriber only when the publisher next sends or
    /// updates its connections. A process that is idle waiting for its input calls this on
    /// every wait timeout: if subscribers came, it hands them the last frame and wakes them.
    /// Returns whether the subscriber set changed.
    ///
    /// The set is compared by the subscribers' ids, not their number: a restarted process's
    /// new subscriber can appear while its dead predecessor's is cleaned up, leaving the number
    /// unchanged, and that new subscriber would never get the last frame.
    pub fn refresh(&self) -> Result<bool, IpcError> {
        self.ports.refresh(&self.name)
    }

    pub fn open(node: &IpcNode, run: &RunName, spec: &ServiceSpec) -> Result<Sender<T>, IpcError> {
        T::open_sender(node, run.service(spec))
    }

    /// Stamp `sent_ns`, publish zero-copy, notify. Returns the stamp.
    pub fn send(&self, mut frame: T) -> Result<u64, IpcError> {
        let t = now_ns();
        frame.header_mut().sent_ns = t;
        self.forward(frame)?;
        Ok(t)
    }

    /// Publish `frame` as it is (its `sent_ns` untouched: a bridge passing on another host's
    /// frame), notify.
    pub fn forward(&self, frame: T) -> Result<(), IpcError> {
        self.ports.forward(&self.name, frame)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Subscribers currently connected.
    pub fn subscribers(&self) -> usize {
        self.ports.subscribers()
    }
}

/// The publisher a frame came from: its iceoryx2 id (unique on the machine, a new one for
/// every publisher a process creates), from the sample's header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Origin(pub u128);

/// Receives frames of one service; its listener is created before its subscriber so that no
/// notification of a sample the subscriber will see is missed.
pub struct Receiver<T: Channel> {
    name: String,
    ports: Box<dyn ReceiverPorts<T>>,
}

/// What a [`Receiver`] does with its iceoryx2 ports (see [`Channel`] for why a trait object).
trait ReceiverPorts<T> {
    fn drain(&self, name: &str, f: &mut dyn FnMut(T, Origin)) -> Result<usize, IpcError>;
    fn sender_pid(&self, origin: Origin) -> Option<u32>;
    fn listener(&self) -> &Listener<ipc::Service>;
    fn publishers(&self) -> usize;
}

struct ReceiverOf<T: Frame> {
    listener: Listener<ipc::Service>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    pubsub: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _event: event::PortFactory<ipc::Service>,
}

fn open_receiver<T: Channel>(node: &IpcNode, name: String) -> Result<Receiver<T>, IpcError> {
    let pubsub = open_pubsub::<T>(node, &name)?;
    let ev = open_event(node, &name)?;
    let listener = ev.listener_builder().create().map_err(|e| IpcError::Port {
        port: "listener",
        service: name.clone(),
        source: e.into(),
    })?;
    let subscriber = pubsub
        .subscriber_builder()
        .buffer_size(qos::SUBSCRIBER_BUFFER)
        .create()
        .map_err(|e| IpcError::Port {
            port: "subscriber",
            service: name.clone(),
            source: e.into(),
        })?;
    let ports = ReceiverOf {
        listener,
        subscriber,
        pubsub,
        _event: ev,
    };
    Ok(Receiver {
        name,
        ports: Box::new(ports),
    })
}

impl<T: Frame> ReceiverPorts<T> for ReceiverOf<T> {
    fn drain(&self, name: &str, f: &mut dyn FnMut(T, Origin)) -> Result<usize, IpcError> {
        let mut n = 0;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    f(*sample.payload(), Origin(sample.origin().value()));
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => {
                    return Err(IpcError::Receive {
                        service: name.to_string(),
                        source: e.into(),
                    })
                }
            }
        }
    }

    fn sender_pid(&self, origin: Origin) -> Option<u32> {
        let mut node = None;
        self.pubsub.dynamic_config().list_publishers(|d| {
            if d.publisher_id.value() == origin.0 {
                node = Some(d.node_id);
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        });
        let pid = node?.pid::<ipc::Service>().ok()?.value();
        u32::try_from(pid).ok().filter(|&p| p > 0)
    }

    fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    fn publishers(&self) -> usize {
        self.pubsub.dynamic_config().number_of_publishers()
    }
}

impl<T: Channel> Receiver<T> {
    pub fn open(
        node: &IpcNode,
        run: &RunName,
        spec: &ServiceSpec,
    ) -> Result<Receiver<T>, IpcError> {
        T::open_receiver(node, run.service(spec))
    }

    /// Copy out every buffered frame, oldest first.
    pub fn drain(&self, mut f: impl FnMut(T)) -> Result<usize, IpcError> {
        self.ports.drain(&self.name, &mut |frame, _| f(frame))
    }

    /// [`Receiver::drain`], with the publisher each frame came from.
    pub fn drain_from(&self, mut f: impl FnMut(T, Origin)) -> Result<usize, IpcError> {
        self.ports.drain(&self.name, &mut f)
    }

    /// The process of the publisher `origin` of this service, while it is connected (read from
    /// the service's publisher list and the id of the publisher's node: a look-up in shared
    /// memory, for a frame that needs one, not for every frame). `None`: that publisher is gone
    /// or its node's process cannot be told.
    pub fn sender_pid(&self, origin: Origin) -> Option<u32> {
        self.ports.sender_pid(origin)
    }

    /// Consume pending notifications without blocking (a WaitSet would otherwise wake again at
    /// once).
    pub fn consume_events(&self) -> Result<(), IpcError> {
        super::wait::consume_events(self.ports.listener(), &self.name)
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        self.ports.listener()
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Publishers currently connected.
    pub fn publishers(&self) -> usize {
        self.ports.publishers()
    }
}
