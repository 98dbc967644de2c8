//! Publish-subscribe + event pairs for messages that are not step frames: the control channel
//! (`copilot swap`), with the control services' own settings (no history, at most four ports of
//! each kind, a buffer of four). Like [`super::channel::Channel`], each message type's code is
//! compiled once, here, behind trait objects.

use super::channel::{open_with_retry, service_name, IpcNode};
use super::IpcError;
use copilot_protocol::control::{ControlReply, ControlRequest};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

/// The control services' settings (docs/DESIGN.md, "Failure handling").
const BUFFER: usize = 4;
const MAX_PORTS: usize = 4;

/// The message types of the control channel (sealed).
pub trait Message: Copy + std::fmt::Debug + ZeroCopySend + 'static + sealed::Sealed {
    #[doc(hidden)]
    fn open_sender(node: &IpcNode, name: &str) -> Result<MessageSender<Self>, IpcError>;
    #[doc(hidden)]
    fn open_receiver(node: &IpcNode, name: &str) -> Result<MessageReceiver<Self>, IpcError>;
}

mod sealed {
    pub trait Sealed {}
}

macro_rules! messages {
    ($($t:ty),* $(,)?) => {$(
        impl sealed::Sealed for $t {}
        impl Message for $t {
            fn open_sender(node: &IpcNode, name: &str) -> Result<MessageSender<Self>, IpcError> {
                open_sender::<$t>(node, name)
            }
            fn open_receiver(
                node: &IpcNode,
                name: &str,
            ) -> Result<MessageReceiver<Self>, IpcError> {
                open_receiver::<$t>(node, name)
            }
        }
    )*};
}

messages!(ControlRequest, ControlReply);

type Pair<T> = (
    publish_subscribe::PortFactory<ipc::Service, T, ()>,
    event::PortFactory<ipc::Service>,
);

fn open_pair<T: Message>(node: &IpcNode, name: &str) -> Result<Pair<T>, IpcError> {
    let sname = service_name(name)?;
    let ps = open_with_retry("publish-subscribe", name, || {
        node.service_builder(&sname)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(BUFFER)
            .max_publishers(MAX_PORTS)
            .max_subscribers(MAX_PORTS)
            .enable_safe_overflow(true)
            .open_or_create()
    })?;
    let ev = open_with_retry("event", name, || {
        node.service_builder(&sname).event().open_or_create()
    })?;
    Ok((ps, ev))
}

fn port_error<'a, E>(port: &'static str, name: &'a str) -> impl FnOnce(E) -> IpcError + 'a
where
    E: std::error::Error + Send + Sync + 'static,
{
    move |e| IpcError::Port {
        port,
        service: name.to_string(),
        source: e.into(),
    }
}

/// Sends messages of one service and wakes its listeners.
pub struct MessageSender<T: Message> {
    name: String,
    ports: Box<dyn SenderPorts<T>>,
}

trait SenderPorts<T> {
    fn send(&self, name: &str, message: T) -> Result<(), IpcError>;
    fn subscribers(&self) -> usize;
}

struct SenderOf<T: Message> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    pair: Pair<T>,
}

fn open_sender<T: Message>(node: &IpcNode, name: &str) -> Result<MessageSender<T>, IpcError> {
    let pair = open_pair::<T>(node, name)?;
    let publisher = pair
        .0
        .publisher_builder()
        .create()
        .map_err(port_error("publisher", name))?;
    let notifier = pair
        .1
        .notifier_builder()
        .create()
        .map_err(port_error("notifier", name))?;
    Ok(MessageSender {
        name: name.to_string(),
        ports: Box::new(SenderOf {
            publisher,
            notifier,
            pair,
        }),
    })
}

impl<T: Message> SenderPorts<T> for SenderOf<T> {
    fn send(&self, name: &str, message: T) -> Result<(), IpcError> {
        self.publisher
            .send_copy(message)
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
        self.pair.0.dynamic_config().number_of_subscribers()
    }
}

impl<T: Message> MessageSender<T> {
    pub fn open(node: &IpcNode, name: &str) -> Result<MessageSender<T>, IpcError> {
        T::open_sender(node, name)
    }

    /// Publish a copy of `message` and notify.
    pub fn send(&self, message: T) -> Result<(), IpcError> {
        self.ports.send(&self.name, message)
    }

    /// Subscribers currently connected.
    pub fn subscribers(&self) -> usize {
        self.ports.subscribers()
    }
}

/// Receives messages of one service; its listener is created before its subscriber, so that no
/// notification of a message the subscriber will see is missed.
pub struct MessageReceiver<T: Message> {
    name: String,
    ports: Box<dyn ReceiverPorts<T>>,
}

trait ReceiverPorts<T> {
    fn receive(&self, name: &str) -> Result<Option<T>, IpcError>;
    fn listener(&self) -> &Listener<ipc::Service>;
}

struct ReceiverOf<T: Message> {
    listener: Listener<ipc::Service>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    _pair: Pair<T>,
}

fn open_receiver<T: Message>(node: &IpcNode, name: &str) -> Result<MessageReceiver<T>, IpcError> {
    let pair = open_pair::<T>(node, name)?;
    let listener = pair
        .1
        .listener_builder()
        .create()
        .map_err(port_error("listener", name))?;
    let subscriber = pair
        .0
        .subscriber_builder()
        .create()
        .map_err(port_error("subscriber", name))?;
    Ok(MessageReceiver {
        name: name.to_string(),
        ports: Box::new(ReceiverOf {
            listener,
            subscriber,
            _pair: pair,
        }),
    })
}

impl<T: Message> ReceiverPorts<T> for ReceiverOf<T> {
    fn receive(&self, name: &str) -> Result<Option<T>, IpcError> {
        match self.subscriber.receive() {
            Ok(sample) => Ok(sample.map(|s| *s.payload())),
            Err(e) => Err(IpcError::Receive {
                service: name.to_string(),
                source: e.into(),
            }),
        }
    }

    fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
}

impl<T: Message> MessageReceiver<T> {
    pub fn open(node: &IpcNode, name: &str) -> Result<MessageReceiver<T>, IpcError> {
        T::open_receiver(node, name)
    }

    /// The oldest buffered message, if any.
    pub fn receive(&self) -> Result<Option<T>, IpcError> {
        self.ports.receive(&self.name)
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        self.ports.listener()
    }
}
