//! The contract's topics as iceoryx2 ports: a [`Publisher`] sends a message and wakes the
//! topic's event service; a [`Subscriber`] owns the listener a WaitSet waits on and drains the
//! samples. Both open their services with exactly the settings of `trifocal_msgs::Topic`, so a
//! process with another payload type or other settings gets a clear error instead of a
//! misread.

use std::fmt::Debug;

use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use trifocal_msgs::{Header, ImageHeader, Message, Topic, event_id};

/// The iceoryx2 node type every process of a run uses.
pub type IpcNode = Node<ipc::Service>;

/// What an iceoryx2 error means for a run, read from its type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IpcFault {
    /// The topic exists with another payload type, size or alignment.
    IncompatibleTypes,
    /// The topic or its event service exists with other settings (history, buffers, ports).
    IncompatibleSettings,
    /// The topic has no room for another port.
    NoRoom,
    /// Anything else: iceoryx2's own name of the error says what.
    Other,
}

impl IpcFault {
    /// What the fault means, for a user.
    fn meaning(self) -> &'static str {
        match self {
            IpcFault::IncompatibleTypes => {
                ": the topic exists with another payload type, size or alignment (another \
                 version of the contract, or a foreign process on our topic name)"
            }
            IpcFault::IncompatibleSettings => {
                ": the topic exists with other settings (another version of the contract, or a \
                 foreign process on our topic name)"
            }
            IpcFault::NoRoom => {
                ": the topic has no room for another port (another run in this domain?)"
            }
            IpcFault::Other => "",
        }
    }
}

/// An iceoryx2 call that failed: what we tried, on which service, and iceoryx2's reason.
#[derive(Debug, thiserror::Error)]
#[error("{what} `{service}`: {reason}{}", fault.meaning())]
pub struct IpcError {
    pub what: &'static str,
    pub service: String,
    /// iceoryx2's name of the error.
    pub reason: String,
    pub fault: IpcFault,
}

/// An iceoryx2 error whose type tells an [`IpcFault`].
trait Classified: Debug {
    fn fault(&self) -> IpcFault;
}

impl Classified for PublishSubscribeOpenOrCreateError {
    fn fault(&self) -> IpcFault {
        use PublishSubscribeOpenError as E;
        match self {
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(e) => match e {
                E::IncompatibleTypes => IpcFault::IncompatibleTypes,
                E::IncompatibleMessagingPattern
                | E::IncompatibleAttributes
                | E::IncompatibleOverflowBehavior
                | E::DoesNotSupportRequestedMinBufferSize
                | E::DoesNotSupportRequestedMinHistorySize
                | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
                | E::DoesNotSupportRequestedAmountOfPublishers
                | E::DoesNotSupportRequestedAmountOfSubscribers
                | E::DoesNotSupportRequestedAmountOfNodes => IpcFault::IncompatibleSettings,
                E::ExceedsMaxNumberOfNodes => IpcFault::NoRoom,
                _ => IpcFault::Other,
            },
            _ => IpcFault::Other,
        }
    }
}

impl Classified for EventOpenOrCreateError {
    fn fault(&self) -> IpcFault {
        use EventOpenError as E;
        match self {
            EventOpenOrCreateError::EventOpenError(e) => match e {
                E::IncompatibleMessagingPattern
                | E::IncompatibleAttributes
                | E::IncompatibleDeadline
                | E::IncompatibleNotifierCreatedEvent
                | E::IncompatibleNotifierDroppedEvent
                | E::IncompatibleNotifierDeadEvent
                | E::DoesNotSupportRequestedAmountOfNotifiers
                | E::DoesNotSupportRequestedAmountOfListeners
                | E::DoesNotSupportRequestedMaxEventId
                | E::DoesNotSupportRequestedAmountOfNodes => IpcFault::IncompatibleSettings,
                E::ExceedsMaxNumberOfNodes => IpcFault::NoRoom,
                _ => IpcFault::Other,
            },
            _ => IpcFault::Other,
        }
    }
}

impl Classified for PublisherCreateError {
    fn fault(&self) -> IpcFault {
        match self {
            PublisherCreateError::ExceedsMaxSupportedPublishers => IpcFault::NoRoom,
            _ => IpcFault::Other,
        }
    }
}

impl Classified for SubscriberCreateError {
    fn fault(&self) -> IpcFault {
        match self {
            SubscriberCreateError::ExceedsMaxSupportedSubscribers => IpcFault::NoRoom,
            _ => IpcFault::Other,
        }
    }
}

impl Classified for NotifierCreateError {
    fn fault(&self) -> IpcFault {
        match self {
            NotifierCreateError::ExceedsMaxSupportedNotifiers => IpcFault::NoRoom,
            _ => IpcFault::Other,
        }
    }
}

impl Classified for ListenerCreateError {
    fn fault(&self) -> IpcFault {
        match self {
            ListenerCreateError::ExceedsMaxSupportedListeners => IpcFault::NoRoom,
            _ => IpcFault::Other,
        }
    }
}

impl IpcError {
    /// An error of `what` on `service`, iceoryx2's `reason` as it names it.
    pub fn new(what: &'static str, service: &str, reason: &dyn Debug, fault: IpcFault) -> Self {
        IpcError {
            what,
            service: service.to_string(),
            reason: format!("{reason:?}"),
            fault,
        }
    }

    /// For `map_err`: an error whose type says nothing more than its name.
    pub(crate) fn on<'a, E: Debug>(
        what: &'static str,
        service: &'a str,
    ) -> impl FnOnce(E) -> IpcError + 'a {
        move |e| IpcError::new(what, service, &e, IpcFault::Other)
    }

    /// For `map_err`: an error whose type tells what it means.
    fn classified<'a, E: Classified>(
        what: &'static str,
        service: &'a str,
    ) -> impl FnOnce(E) -> IpcError + 'a {
        move |e| IpcError::new(what, service, &e, e.fault())
    }
}

type PubSub<M> = PortFactory<ipc::Service, M, ()>;

/// Samples this process has sent, over every [`Publisher`]: iceoryx2 0.10 allocates one small
/// block on the heap per loaned sample, so a service's steady state is proven allocation-free
/// of our own code by its allocations matching this count.
static SENT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// See [`SENT`].
pub fn samples_sent() -> u64 {
    SENT.load(std::sync::atomic::Ordering::Relaxed)
}

/// Samples this process has sent per topic, in the order of `trifocal_msgs::every_topic`: what
/// a recording is checked against (`sent_<service>.txt`).
static SENT_PER_TOPIC: [std::sync::atomic::AtomicU64; TOPICS] =
    [const { std::sync::atomic::AtomicU64::new(0) }; TOPICS];
const TOPICS: usize = trifocal_msgs::ALL_TOPICS.len() + trifocal_msgs::IMAGE_TOPICS.len();

fn topic_index(topic: &Topic) -> usize {
    trifocal_msgs::every_topic()
        .position(|t| t == *topic)
        .expect("a topic of the contract")
}

fn count_sent(index: usize) {
    SENT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    SENT_PER_TOPIC[index].fetch_add(1, std::sync::atomic::Ordering::Relaxed);
}

/// Samples this process has sent on each topic it sent on.
pub fn sent_per_topic() -> Vec<(Topic, u64)> {
    trifocal_msgs::every_topic()
        .zip(&SENT_PER_TOPIC)
        .map(|(t, n)| (t, n.load(std::sync::atomic::Ordering::Relaxed)))
        .filter(|(_, n)| *n > 0)
        .collect()
}

/// A publish-subscribe builder with the contract's settings of `topic` (every participant
/// must open the topic with exactly these).
fn with_settings<P, U>(
    builder: iceoryx2::service::builder::publish_subscribe::Builder<P, U, ipc::Service>,
    topic: &Topic,
) -> iceoryx2::service::builder::publish_subscribe::Builder<P, U, ipc::Service>
where
    P: Debug + iceoryx2::prelude::IceoryxSend + ?Sized,
    U: Debug + ZeroCopySend,
{
    builder
        .history_size(topic.history)
        .subscriber_max_buffer_size(topic.buffer)
        .max_publishers(topic.max_publishers)
        .max_subscribers(topic.max_subscribers)
}

fn service_name(topic: &Topic) -> Result<ServiceName, IpcError> {
    ServiceName::new(topic.service).map_err(IpcError::on("name", topic.service))
}

fn open_topic<M: Message>(node: &IpcNode, topic: &Topic) -> Result<PubSub<M>, IpcError> {
    let builder = node
        .service_builder(&service_name(topic)?)
        .publish_subscribe::<M>();
    with_settings(builder, topic)
        .open_or_create()
        .map_err(IpcError::classified("cannot open topic", topic.service))
}

fn open_event(
    node: &IpcNode,
    topic: &Topic,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
    let name = ServiceName::new(topic.event).map_err(IpcError::on("name", topic.event))?;
    node.service_builder(&name)
        .event()
        .open_or_create()
        .map_err(IpcError::classified(
            "cannot open event service",
            topic.event,
        ))
}

/// The notifier a publisher wakes its topic's subscribers with.
fn create_notifier(node: &IpcNode, topic: &Topic) -> Result<Notifier<ipc::Service>, IpcError> {
    open_event(node, topic)?
        .notifier_builder()
        .create()
        .map_err(IpcError::classified(
            "cannot create a notifier on",
            topic.event,
        ))
}

/// The listener a subscriber is woken on.
fn create_listener(node: &IpcNode, topic: &Topic) -> Result<Listener<ipc::Service>, IpcError> {
    open_event(node, topic)?
        .listener_builder()
        .create()
        .map_err(IpcError::classified(
            "cannot create a listener on",
            topic.event,
        ))
}

/// A port on one topic of the contract: a [`Publisher`] or a [`Subscriber`].
pub trait Port {
    /// The topic it is on.
    fn topic(&self) -> Topic;
    /// (publishers, subscribers) connected to the topic now, every process's.
    fn connections(&self) -> (usize, usize);
}

/// (publishers, subscribers) connected to a topic, a message's or an image's.
fn connections<P, H>(service: &PortFactory<ipc::Service, P, H>) -> (usize, usize)
where
    P: IceoryxSend + Debug + ?Sized,
    H: Debug + ZeroCopySend,
{
    let d = service.dynamic_config();
    (d.number_of_publishers(), d.number_of_subscribers())
}

/// Publishes one topic and notifies its event service after every send.
pub struct Publisher<M: Message> {
    service: PubSub<M>,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, M, ()>,
    notifier: Notifier<ipc::Service>,
    /// Its topic's slot in [`SENT_PER_TOPIC`].
    index: usize,
}

impl<M: Message> Publisher<M> {
    pub fn new(node: &IpcNode) -> Result<Self, IpcError> {
        let topic = M::TOPIC;
        let service = open_topic::<M>(node, &topic)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(IpcError::classified(
                "cannot create a publisher on",
                topic.service,
            ))?;
        let notifier = create_notifier(node, &topic)?;
        Ok(Self {
            service,
            publisher,
            notifier,
            index: topic_index(&topic),
        })
    }

    /// Loans a sample, zeroes it in place, lets `fill` write it, stamps `publish_ns`, sends and
    /// wakes the subscribers. No copy of the payload; the only heap allocation is iceoryx2
    /// 0.10's own, one small block per loan ([`samples_sent`]).
    pub fn send(&self, fill: impl FnOnce(&mut M)) -> Result<(), IpcError> {
        let topic = M::TOPIC.service;
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(IpcError::on("cannot loan a sample on", topic))?;
        let message = M::zero_in_place(sample.payload_mut());
        fill(message);
        message.header_mut().stamp_publish();
        // SAFETY: `zero_in_place` initialised the payload.
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(IpcError::on("cannot send on", topic))?;
        count_sent(self.index);
        self.notifier
            .notify_with_custom_event_id(EventId::new(event_id::SENT))
            .map_err(IpcError::on("cannot notify", M::TOPIC.event))?;
        Ok(())
    }

    /// Delivers the history to subscribers that connected since the last call (iceoryx2 #1641:
    /// only the publisher can).
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.publisher.update_connections().map_err(IpcError::on(
            "cannot update connections of",
            M::TOPIC.service,
        ))
    }
}

impl<M: Message> Port for Publisher<M> {
    fn topic(&self) -> Topic {
        M::TOPIC
    }

    fn connections(&self) -> (usize, usize) {
        connections(&self.service)
    }
}

/// Wakes the subscribers of a topic without a sample (they drain and find none): for an
/// order on another topic that a process reads on every wake-up (the launcher's resume order,
/// which the plant reads when a command's event wakes it).
pub struct Waker {
    notifier: Notifier<ipc::Service>,
    topic: Topic,
}

impl Waker {
    pub fn new(node: &IpcNode, topic: Topic) -> Result<Self, IpcError> {
        Ok(Self {
            notifier: create_notifier(node, &topic)?,
            topic,
        })
    }

    pub fn wake(&self) -> Result<(), IpcError> {
        self.notifier
            .notify_with_custom_event_id(EventId::new(event_id::SENT))
            .map(|_| ())
            .map_err(IpcError::on("cannot notify", self.topic.event))
    }
}

/// Subscribes to one topic, with the listener of its event service for a WaitSet.
pub struct Subscriber<M: Message> {
    service: PubSub<M>,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, M, ()>,
    /// `None` for a polled subscriber: publishers then wake nobody on its behalf.
    listener: Option<Listener<ipc::Service>>,
}

impl<M: Message> Subscriber<M> {
    /// `buffer`: samples kept for this subscriber, at most the topic's buffer (control-path
    /// consumers need a few; a recorder takes them all).
    pub fn new(node: &IpcNode, buffer: usize) -> Result<Self, IpcError> {
        Self::create(node, buffer, true)
    }

    /// A subscriber without a listener, for a consumer that reads on its own schedule (the
    /// launcher recording a realtime run on its supervision tick): no publisher spends a
    /// wake-up on it.
    pub fn polled(node: &IpcNode, buffer: usize) -> Result<Self, IpcError> {
        Self::create(node, buffer, false)
    }

    fn create(node: &IpcNode, buffer: usize, evented: bool) -> Result<Self, IpcError> {
        let topic = M::TOPIC;
        // The listener first: a subscriber others can count (the launcher's start condition)
        // must already have its wake-up, or a sample sent in between would wake nobody.
        let listener = if evented {
            Some(create_listener(node, &topic)?)
        } else {
            None
        };
        let service = open_topic::<M>(node, &topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, topic.buffer))
            .create()
            .map_err(IpcError::classified(
                "cannot create a subscriber on",
                topic.service,
            ))?;
        Ok(Self {
            service,
            subscriber,
            listener,
        })
    }

    /// What a WaitSet attaches to. Panics for a [`Subscriber::polled`] one (a programming
    /// error: it has none).
    pub fn listener(&self) -> &Listener<ipc::Service> {
        self.listener
            .as_ref()
            .expect("an evented subscriber (Subscriber::new) has a listener")
    }

    /// Consumes the wake-ups, then hands every queued sample to `f`, oldest first. Returns how
    /// many there were.
    pub fn drain(&self, mut f: impl FnMut(&M)) -> Result<usize, IpcError> {
        self.clear_wakeups()?;
        let mut n = 0;
        while self.take_one(&mut f)? {
            n += 1;
        }
        Ok(n)
    }

    /// Hands the oldest queued sample to `f`; `false` when there was none. For a consumer
    /// that must look at another topic between two samples (the tensor service reads new
    /// reference views before every frame).
    pub fn take_one(&self, f: impl FnOnce(&M)) -> Result<bool, IpcError> {
        match self
            .subscriber
            .receive()
            .map_err(IpcError::on("cannot receive on", M::TOPIC.service))?
        {
            Some(sample) => {
                f(sample.payload());
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Consumes the pending wake-ups only (before [`Subscriber::take_one`] loops).
    pub fn clear_wakeups(&self) -> Result<(), IpcError> {
        if let Some(listener) = &self.listener {
            listener
                .try_wait(|_| {})
                .map_err(IpcError::on("cannot read wake-ups of", M::TOPIC.event))?;
        }
        Ok(())
    }
}

impl<M: Message> Port for Subscriber<M> {
    fn topic(&self) -> Topic {
        M::TOPIC
    }

    fn connections(&self) -> (usize, usize) {
        connections(&self.service)
    }
}

/// A WaitSet (the launcher's, which waits on several topics and a timer; signals handled:
/// SIGTERM / SIGINT end the wait).
pub fn waitset() -> Result<iceoryx2::waitset::WaitSet<ipc::Service>, IpcError> {
    WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(IpcError::on("cannot create a WaitSet for", "the launcher"))
}

type ImageService = PortFactory<ipc::Service, [u8], ImageHeader>;

fn open_image_topic(node: &IpcNode, topic: &Topic) -> Result<ImageService, IpcError> {
    let builder = node
        .service_builder(&service_name(topic)?)
        .publish_subscribe::<[u8]>()
        .user_header::<ImageHeader>();
    // Sized payloads and slices open through two different iceoryx2 impls: the settings are
    // shared, the opening is not.
    with_settings(builder, topic)
        .open_or_create()
        .map_err(IpcError::classified("cannot open topic", topic.service))
}

/// Publishes images of one size on an image topic (`trifocal_msgs::image`): each frame is a
/// loaned slice the caller writes the pixels into, in place, then sent and notified.
pub struct ImagePublisher {
    topic: Topic,
    service: ImageService,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], ImageHeader>,
    notifier: Notifier<ipc::Service>,
    /// The header every frame starts from (size, stride, format).
    shape: ImageHeader,
    /// Its topic's slot in [`SENT_PER_TOPIC`].
    index: usize,
}

impl ImagePublisher {
    /// A publisher of `width` x `height` mono8 images (tight stride) on `topic`. Its shared
    /// memory holds frames of exactly that size.
    pub fn new(node: &IpcNode, topic: Topic, width: u32, height: u32) -> Result<Self, IpcError> {
        let shape = ImageHeader::mono8(Header::default(), 0.0, width, height);
        shape.check(shape.payload_len()).map_err(|e| IpcError {
            what: "cannot publish images on",
            service: topic.service.to_string(),
            reason: e.to_string(),
            fault: IpcFault::Other,
        })?;
        let service = open_image_topic(node, &topic)?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(shape.payload_len())
            .create()
            .map_err(IpcError::classified(
                "cannot create a publisher on",
                topic.service,
            ))?;
        let notifier = create_notifier(node, &topic)?;
        Ok(Self {
            index: topic_index(&topic),
            topic,
            service,
            publisher,
            notifier,
            shape,
        })
    }

    /// Loans a frame (zeroed), lets `fill` write its header fields (seq, stamps, time) and its
    /// pixels in place, stamps `publish_ns`, sends it and wakes the subscribers. `fill`'s error
    /// drops the frame unsent and is returned.
    pub fn send<E>(
        &self,
        fill: impl FnOnce(&mut ImageHeader, &mut [u8]) -> Result<(), E>,
    ) -> Result<Result<(), E>, IpcError> {
        let service = self.topic.service;
        let mut uninit = self
            .publisher
            .loan_slice_uninit(self.shape.payload_len())
            .map_err(IpcError::on("cannot loan a sample on", service))?;
        // Zeroed with one memset (iceoryx2's `loan_slice` writes element by element: 20 ms
        // for 8 MiB in a debug build), so that `fill` gets initialised bytes.
        let slots = uninit.payload_mut();
        // SAFETY: `slots` is the loaned slice, `len` bytes long; zero bytes are valid `u8`s.
        unsafe { core::ptr::write_bytes(slots.as_mut_ptr(), 0, slots.len()) };
        // SAFETY: every byte was written just above.
        let mut sample = unsafe { uninit.assume_init() };
        let mut header = self.shape;
        if let Err(e) = fill(&mut header, sample.payload_mut()) {
            return Ok(Err(e));
        }
        // The shape is the publisher's: a fill cannot announce another size.
        header.width = self.shape.width;
        header.height = self.shape.height;
        header.stride = self.shape.stride;
        header.format = self.shape.format;
        header.header.stamp_publish();
        *sample.user_header_mut() = header;
        sample
            .send()
            .map_err(IpcError::on("cannot send on", service))?;
        count_sent(self.index);
        self.notifier
            .notify_with_custom_event_id(EventId::new(event_id::SENT))
            .map_err(IpcError::on("cannot notify", self.topic.event))?;
        Ok(Ok(()))
    }

    /// See [`Publisher::update_connections`].
    pub fn update_connections(&self) -> Result<(), IpcError> {
        self.publisher.update_connections().map_err(IpcError::on(
            "cannot update connections of",
            self.topic.service,
        ))
    }
}

impl Port for ImagePublisher {
    fn topic(&self) -> Topic {
        self.topic
    }

    fn connections(&self) -> (usize, usize) {
        connections(&self.service)
    }
}

/// An image topic's connection counts, with no port of its own (the launcher's start condition:
/// it neither sends nor reads images).
pub struct ImageTopicWatch {
    topic: Topic,
    service: ImageService,
}

impl ImageTopicWatch {
    pub fn new(node: &IpcNode, topic: Topic) -> Result<Self, IpcError> {
        Ok(Self {
            topic,
            service: open_image_topic(node, &topic)?,
        })
    }
}

impl Port for ImageTopicWatch {
    fn topic(&self) -> Topic {
        self.topic
    }

    fn connections(&self) -> (usize, usize) {
        connections(&self.service)
    }
}

/// Subscribes to an image topic, with the listener of its event service.
pub struct ImageSubscriber {
    topic: Topic,
    service: ImageService,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], ImageHeader>,
    listener: Listener<ipc::Service>,
}

impl ImageSubscriber {
    pub fn new(node: &IpcNode, topic: Topic) -> Result<Self, IpcError> {
        // The listener first, as for `Subscriber`.
        let listener = create_listener(node, &topic)?;
        let service = open_image_topic(node, &topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(topic.buffer)
            .create()
            .map_err(IpcError::classified(
                "cannot create a subscriber on",
                topic.service,
            ))?;
        Ok(Self {
            topic,
            service,
            subscriber,
            listener,
        })
    }

    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Consumes the wake-ups and hands every queued image to `f`, oldest first, in place (a
    /// recorder, a benchmark). Returns how many there were.
    pub fn drain(&self, mut f: impl FnMut(&ImageHeader, &[u8])) -> Result<usize, IpcError> {
        self.listener
            .try_wait(|_| {})
            .map_err(IpcError::on("cannot read wake-ups of", self.topic.event))?;
        let mut n = 0;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(IpcError::on("cannot receive on", self.topic.service))?
        {
            f(sample.user_header(), sample.payload());
            n += 1;
        }
        Ok(n)
    }

    /// Consumes the wake-ups and hands the newest queued image to `f` (older ones are dropped:
    /// a tracker works on the latest frame), in place: its header and its bytes as received.
    /// `None` when none was queued. The header is not checked: see `ImageHeader::check`.
    pub fn latest<R>(
        &self,
        f: impl FnOnce(&ImageHeader, &[u8]) -> R,
    ) -> Result<Option<R>, IpcError> {
        self.listener
            .try_wait(|_| {})
            .map_err(IpcError::on("cannot read wake-ups of", self.topic.event))?;
        let mut newest = None;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(IpcError::on("cannot receive on", self.topic.service))?
        {
            newest = Some(sample);
        }
        Ok(newest.map(|s| f(s.user_header(), s.payload())))
    }
}

impl Port for ImageSubscriber {
    fn topic(&self) -> Topic {
        self.topic
    }

    fn connections(&self) -> (usize, usize) {
        connections(&self.service)
    }
}
