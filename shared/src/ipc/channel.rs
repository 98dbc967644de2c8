//! A publish-subscribe service paired with an event service of the same name.

use super::{clock::now_ns, IpcError};
use crate::frames::{Frame, Role};
use crate::services::{qos, RunName, ServiceSpec};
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
    let name = run.node_name(role);
    let node_name = NodeName::new(&name).map_err(|e| IpcError::Name {
        name: name.clone(),
        detail: format!("{e:?}"),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::iox(format!("creating node {name}"), e))
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::Name {
        name: name.to_string(),
        detail: format!("{e:?}"),
    })
}

fn open_pubsub<T: Frame>(
    node: &IpcNode,
    name: &str,
) -> Result<publish_subscribe::PortFactory<ipc::Service, T, ()>, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .history_size(qos::HISTORY)
        .subscriber_max_buffer_size(qos::SUBSCRIBER_BUFFER)
        .max_publishers(qos::MAX_PUBLISHERS)
        .max_subscribers(qos::MAX_SUBSCRIBERS)
        .max_nodes(qos::MAX_NODES)
        .enable_safe_overflow(qos::SAFE_OVERFLOW)
        .open_or_create()
        .map_err(|e| IpcError::iox(format!("opening publish-subscribe service {name}"), e))
}

fn open_event(node: &IpcNode, name: &str) -> Result<event::PortFactory<ipc::Service>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(qos::MAX_NOTIFIERS)
        .max_listeners(qos::MAX_LISTENERS)
        .event_id_max_value(qos::EVENT_ID_MAX_VALUE)
        .max_nodes(qos::MAX_NODES)
        .open_or_create()
        .map_err(|e| IpcError::iox(format!("opening event service {name}"), e))
}

/// A service pair kept open without ports, so that it exists before any role process starts.
pub struct ServiceHold<T: Frame> {
    _pubsub: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _event: event::PortFactory<ipc::Service>,
}

/// Create (or open) the publish-subscribe and event service of `spec` and keep them open.
/// Roles started at the same moment race in iceoryx2's `open_or_create` when none of them finds
/// the service: an opener can see a service that is still being created and fail with
/// `DoesNotExist` (seen with every process on one CPU under SCHED_FIFO, where the creator gets
/// no CPU while the others retry). The orchestrator therefore creates every service first.
pub fn hold<T: Frame>(
    node: &IpcNode,
    run: &RunName,
    spec: &ServiceSpec,
) -> Result<ServiceHold<T>, IpcError> {
    let name = run.service(spec);
    Ok(ServiceHold {
        _pubsub: open_pubsub::<T>(node, &name)?,
        _event: open_event(node, &name)?,
    })
}

/// Publishes frames of one service and wakes its listeners.
pub struct Sender<T: Frame> {
    name: String,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    known_subscribers: std::cell::Cell<usize>,
    _pubsub: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _event: event::PortFactory<ipc::Service>,
}

impl<T: Frame> Sender<T> {
    /// iceoryx2 delivers the history to a late subscriber only when the publisher next sends or
    /// updates its connections. A process that is idle waiting for its input calls this on
    /// every wait timeout: if subscribers came, it hands them the last frame and wakes them.
    /// Returns whether the subscriber set changed.
    pub fn refresh(&self) -> Result<bool, IpcError> {
        let n = self.subscribers();
        let before = self.known_subscribers.replace(n);
        if n == before {
            return Ok(false);
        }
        self.publisher
            .update_connections()
            .map_err(|e| IpcError::iox(format!("updating connections on {}", self.name), e))?;
        if n > before {
            self.notifier
                .notify()
                .map_err(|e| IpcError::iox(format!("notifying on {}", self.name), e))?;
        }
        Ok(true)
    }

    pub fn open(node: &IpcNode, run: &RunName, spec: &ServiceSpec) -> Result<Sender<T>, IpcError> {
        let name = run.service(spec);
        let pubsub = open_pubsub::<T>(node, &name)?;
        let ev = open_event(node, &name)?;
        let publisher = pubsub
            .publisher_builder()
            .create()
            .map_err(|e| IpcError::iox(format!("creating publisher on {name}"), e))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|e| IpcError::iox(format!("creating notifier on {name}"), e))?;
        Ok(Sender {
            name,
            publisher,
            notifier,
            known_subscribers: std::cell::Cell::new(
                pubsub.dynamic_config().number_of_subscribers(),
            ),
            _pubsub: pubsub,
            _event: ev,
        })
    }

    /// Stamp `sent_ns`, publish zero-copy, notify. Returns the stamp.
    pub fn send(&self, mut frame: T) -> Result<u64, IpcError> {
        let t = now_ns();
        frame.header_mut().sent_ns = t;
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| IpcError::iox(format!("loaning a sample on {}", self.name), e))?;
        sample
            .write_payload(frame)
            .send()
            .map_err(|e| IpcError::iox(format!("sending on {}", self.name), e))?;
        self.notifier
            .notify()
            .map_err(|e| IpcError::iox(format!("notifying on {}", self.name), e))?;
        Ok(t)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Subscribers currently connected.
    pub fn subscribers(&self) -> usize {
        self._pubsub.dynamic_config().number_of_subscribers()
    }
}

/// Receives frames of one service; its listener is created before its subscriber so that no
/// notification of a sample the subscriber will see is missed.
pub struct Receiver<T: Frame> {
    name: String,
    listener: Listener<ipc::Service>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    pubsub: publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _event: event::PortFactory<ipc::Service>,
}

impl<T: Frame> Receiver<T> {
    pub fn open(
        node: &IpcNode,
        run: &RunName,
        spec: &ServiceSpec,
    ) -> Result<Receiver<T>, IpcError> {
        let name = run.service(spec);
        let pubsub = open_pubsub::<T>(node, &name)?;
        let ev = open_event(node, &name)?;
        let listener = ev
            .listener_builder()
            .create()
            .map_err(|e| IpcError::iox(format!("creating listener on {name}"), e))?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(qos::SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| IpcError::iox(format!("creating subscriber on {name}"), e))?;
        Ok(Receiver {
            name,
            listener,
            subscriber,
            pubsub,
            _event: ev,
        })
    }

    /// Copy out every buffered frame, oldest first.
    pub fn drain(&self, mut f: impl FnMut(T)) -> Result<usize, IpcError> {
        let mut n = 0;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    f(*sample.payload());
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => return Err(IpcError::iox(format!("receiving on {}", self.name), e)),
            }
        }
    }

    /// Consume pending notifications without blocking (a WaitSet would otherwise wake again at
    /// once).
    pub fn consume_events(&self) -> Result<(), IpcError> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| IpcError::iox(format!("consuming events on {}", self.name), e))
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Publishers currently connected.
    pub fn publishers(&self) -> usize {
        self.pubsub.dynamic_config().number_of_publishers()
    }
}
