//! Typed ports: fixed-size messages ([`Output`], [`Input`]) and byte slices
//! with a typed header ([`SliceOutput`], [`SliceInput`]: frames, results).

use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::fmt::Debug;
use std::sync::atomic::Ordering;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use rigcal_messages::*;
use rigcal_pipeline::{PortType, ResolvedPort};

use crate::{Ipc, Runtime, RuntimeError};

/// Messages that belong to a numbered stream (per camera), so a receiver
/// can count what it missed.
pub trait Sequenced {
    /// The stream the message belongs to: its camera, empty for streams without one.
    fn stream(&self) -> CameraId;
    /// The message's sequence number within that stream.
    fn seq(&self) -> u64;
}

macro_rules! sequenced {
    ($t:ty, $stream:expr, $seq:ident) => {
        impl Sequenced for $t {
            fn stream(&self) -> CameraId {
                #[allow(clippy::redundant_closure_call)]
                ($stream)(self)
            }
            fn seq(&self) -> u64 {
                self.$seq
            }
        }
    };
}
sequenced!(FrameHeader, |m: &FrameHeader| m.camera_id, seq);
sequenced!(Corners, |m: &Corners| m.camera_id, frame_seq);
sequenced!(Pose, |_m: &Pose| CameraId::default(), seq);
sequenced!(LiftState, |_m: &LiftState| CameraId::default(), seq);
sequenced!(Command, |_m: &Command| CameraId::default(), seq);
sequenced!(ResultHeader, |m: &ResultHeader| m.camera_id, seq);
sequenced!(Ack, |m: &Ack| m.camera_id, seq);

/// Which `PortType` a Rust message type is.
pub trait PortMessage: Debug + ZeroCopySend + WireType + Sequenced + Copy + 'static {
    /// The port type that carries it.
    const PORT_TYPE: PortType;
}
impl PortMessage for Corners {
    const PORT_TYPE: PortType = PortType::Corners;
}
impl PortMessage for Pose {
    const PORT_TYPE: PortType = PortType::Pose;
}
impl PortMessage for LiftState {
    const PORT_TYPE: PortType = PortType::LiftState;
}
impl PortMessage for Command {
    const PORT_TYPE: PortType = PortType::Command;
}
impl PortMessage for Ack {
    const PORT_TYPE: PortType = PortType::Ack;
}
impl PortMessage for FrameHeader {
    const PORT_TYPE: PortType = PortType::Frame;
}
impl PortMessage for ResultHeader {
    const PORT_TYPE: PortType = PortType::CalibrationResult;
}

struct Endpoint<'rt> {
    rt: &'rt Runtime,
    cfg: ResolvedPort,
}

impl Endpoint<'_> {
    /// Refuses a payload larger than the port's configured `max_bytes`.
    fn check_len(&self, len: usize) -> Result<(), RuntimeError> {
        if len as u64 > self.cfg.max_bytes {
            return Err(RuntimeError::PayloadTooLarge {
                node: self.rt.config.node_id.clone(),
                port: self.cfg.port.clone(),
                service: self.cfg.service.clone(),
                len,
                max_bytes: self.cfg.max_bytes,
            });
        }
        Ok(())
    }

    /// After a send: count it and wake the subscribers.
    fn sent(&self, notifier: &Notifier<Ipc>) -> Result<(), RuntimeError> {
        self.rt.stats.sent.fetch_add(1, Ordering::Relaxed);
        notifier
            .notify()
            .map_err(|e| self.err(format!("cannot notify: {e:?}")))?;
        Ok(())
    }

    /// After a receive: a message of another layout version is dropped and
    /// counted (reported once per port); otherwise it is counted and its
    /// sequence gaps are added to the drops. Returns whether to deliver it.
    fn admit<M: PortMessage>(&self, m: &M, gaps: &GapCounter, skew_reported: &Cell<bool>) -> bool {
        if let Err(skew) = m.check_version() {
            self.rt.stats.dropped.fetch_add(1, Ordering::Relaxed);
            if !skew_reported.replace(true) {
                eprintln!("{}: dropping messages: {}", self.cfg.port, skew);
            }
            return false;
        }
        self.rt.stats.received.fetch_add(1, Ordering::Relaxed);
        let missed = gaps.observe(m.stream(), m.seq());
        self.rt.stats.dropped.fetch_add(missed, Ordering::Relaxed);
        true
    }

    fn err(&self, what: impl Into<String>) -> RuntimeError {
        RuntimeError::Port {
            node: self.rt.config.node_id.clone(),
            port: self.cfg.port.clone(),
            service: self.cfg.service.clone(),
            what: what.into(),
        }
    }

    fn open_error(
        &self,
        e: PublishSubscribeOpenOrCreateError,
        type_name: &'static str,
    ) -> RuntimeError {
        match e {
            PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IncompatibleTypes,
            ) => RuntimeError::SchemaSkew {
                node: self.rt.config.node_id.clone(),
                port: self.cfg.port.clone(),
                service: self.cfg.service.clone(),
                type_name,
            },
            other => self.err(format!(
                "cannot open the publish-subscribe service: {other:?}"
            )),
        }
    }

    fn service_name(&self, suffix: &str) -> Result<ServiceName, RuntimeError> {
        let name = format!("{}{suffix}", self.cfg.service);
        ServiceName::new(&name).map_err(|e| self.err(format!("bad service name {name:?}: {e:?}")))
    }

    /// The event service beside the data service.
    fn event(
        &self,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, RuntimeError> {
        self.rt
            .node
            .service_builder(&self.service_name("/event")?)
            .event()
            .max_notifiers(2)
            .max_listeners(self.cfg.subscribers)
            .max_nodes(self.cfg.subscribers + 2)
            .open_or_create()
            .map_err(|e| self.err(format!("cannot open the event service: {e:?}")))
    }
}

/// The QoS both ends of a service use; see `ResolvedPort`.
macro_rules! qos {
    ($builder:expr, $cfg:expr) => {
        $builder
            // A restarted producer may briefly coexist with its dead
            // predecessor until iceoryx2 cleans the latter up.
            .max_publishers(2)
            .max_subscribers($cfg.subscribers)
            .max_nodes($cfg.subscribers + 2)
            .subscriber_max_buffer_size($cfg.queue_depth)
            .history_size($cfg.history)
            .subscriber_max_borrowed_samples(2)
            // A slow consumer loses the oldest samples (counted as drops by
            // sequence gaps) instead of stalling the producer.
            .enable_safe_overflow(true)
    };
}

fn check_type(rt: &Runtime, cfg: &ResolvedPort, want: PortType) -> Result<(), RuntimeError> {
    if cfg.ty != want {
        return Err(RuntimeError::WrongPortType {
            node: rt.config.node_id.clone(),
            port: cfg.port.clone(),
            declared: cfg.ty.name().to_string(),
            requested: want.name(),
        });
    }
    Ok(())
}

/// Counts gaps in per-stream sequence numbers.
#[derive(Default)]
struct GapCounter(RefCell<HashMap<CameraId, u64>>);

impl GapCounter {
    fn observe(&self, stream: CameraId, seq: u64) -> u64 {
        let mut map = self.0.borrow_mut();
        let missed = match map.get(&stream) {
            Some(&last) if seq > last + 1 => seq - last - 1,
            _ => 0,
        };
        let e = map.entry(stream).or_insert(seq);
        *e = (*e).max(seq);
        missed
    }
}

// ---------------------------------------------------------------- fixed size

/// Publishes fixed-size messages of type `T`.
pub struct Output<'rt, T: PortMessage> {
    ep: Endpoint<'rt>,
    service: PubSubFactory<Ipc, T, ()>,
    publisher: Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
}

impl<T: PortMessage> Output<'_, T> {
    /// Sends `value` to every subscriber and notifies their listeners; counted as sent.
    pub fn send(&self, value: T) -> Result<(), RuntimeError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| self.ep.err(format!("cannot loan a sample: {e:?}")))?;
        sample
            .write_payload(value)
            .send()
            .map_err(|e| self.ep.err(format!("cannot send: {e:?}")))?;
        self.ep.sent(&self.notifier)
    }

    /// Subscribers connected right now.
    pub fn subscriber_count(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory;
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Waits up to `timeout` (wall) until every consumer the pipeline
    /// declares is connected, so a source's first messages reach all of
    /// them alike (a live run and its recording then hold the same
    /// messages). `false` when the timeout passed first.
    pub fn await_consumers(&self, timeout: std::time::Duration) -> bool {
        let t0 = std::time::Instant::now();
        while self.subscriber_count() < self.ep.cfg.consumers {
            if t0.elapsed() > timeout {
                return false;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        true
    }

    /// The port's resolved config (name, service, type, QoS).
    pub fn port(&self) -> &ResolvedPort {
        &self.ep.cfg
    }
}

/// Receives fixed-size messages of type `T`.
pub struct Input<'rt, T: PortMessage> {
    ep: Endpoint<'rt>,
    service: PubSubFactory<Ipc, T, ()>,
    subscriber: Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
    gaps: GapCounter,
    skew_reported: Cell<bool>,
}

impl<T: PortMessage> Input<'_, T> {
    /// The next message, copied out of shared memory; `None` when empty.
    /// Messages of another layout version are dropped and counted.
    pub fn receive(&self) -> Result<Option<T>, RuntimeError> {
        loop {
            let Some(sample) = self
                .subscriber
                .receive()
                .map_err(|e| self.ep.err(format!("cannot receive: {e:?}")))?
            else {
                return Ok(None);
            };
            let value = *sample.payload();
            if self.ep.admit(&value, &self.gaps, &self.skew_reported) {
                return Ok(Some(value));
            }
        }
    }

    /// Publishers connected right now (is the producer up?).
    pub fn publisher_count(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory;
        self.service.dynamic_config().number_of_publishers()
    }

    /// The port's resolved config (name, service, type, QoS).
    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    /// The listener that fires when a message arrives, for [`Runtime::wait`](crate::Runtime::wait).
    pub fn port(&self) -> &ResolvedPort {
        &self.ep.cfg
    }
}

// ---------------------------------------------------------------- slices

/// Publishes byte slices with a typed header `H` (frames, results): the
/// payload is loaned from shared memory and written in place.
pub struct SliceOutput<'rt, H: PortMessage + Default> {
    ep: Endpoint<'rt>,
    service: PubSubFactory<Ipc, [u8], H>,
    publisher: Publisher<Ipc, [u8], H>,
    notifier: Notifier<Ipc>,
}

impl<H: PortMessage + Default> SliceOutput<'_, H> {
    /// Loans `len` bytes, lets `fill` write them in place, sends. `fill`'s
    /// writes are the only copy of the payload.
    pub fn send_with(
        &self,
        header: H,
        len: usize,
        fill: impl FnOnce(&mut [u8]),
    ) -> Result<(), RuntimeError> {
        self.send_filled(len, |bytes| {
            fill(bytes);
            header
        })
    }

    /// Loans `len` bytes, lets `fill` write them in place and return the
    /// header, sends. For producers whose header depends on the payload or
    /// on when it was complete (a stamp taken after the copy).
    pub fn send_filled(
        &self,
        len: usize,
        fill: impl FnOnce(&mut [u8]) -> H,
    ) -> Result<(), RuntimeError> {
        self.ep.check_len(len)?;
        let mut sample = self
            .publisher
            .loan_slice(len)
            .map_err(|e| self.ep.err(format!("cannot loan {len} bytes: {e:?}")))?;
        *sample.user_header_mut() = fill(sample.payload_mut());
        sample
            .send()
            .map_err(|e| self.ep.err(format!("cannot send: {e:?}")))?;
        self.ep.sent(&self.notifier)
    }

    /// Copies `bytes` into a loaned slice, then takes the header from
    /// `header` (so a stamp in it is taken after the copy), sends.
    pub fn send_copy_then(
        &self,
        bytes: &[u8],
        header: impl FnOnce() -> H,
    ) -> Result<(), RuntimeError> {
        self.ep.check_len(bytes.len())?;
        let sample = self.publisher.loan_slice_uninit(bytes.len()).map_err(|e| {
            self.ep
                .err(format!("cannot loan {} bytes: {e:?}", bytes.len()))
        })?;
        let mut sample = sample;
        copy_into_shared(sample.payload_mut(), bytes);
        // SAFETY: copy_into_shared wrote every byte of the payload.
        let mut sample = unsafe { sample.assume_init() };
        *sample.user_header_mut() = header();
        sample
            .send()
            .map_err(|e| self.ep.err(format!("cannot send: {e:?}")))?;
        self.ep.sent(&self.notifier)
    }

    /// Sends a copy of `bytes` (one copy: into shared memory).
    pub fn send_copy(&self, header: H, bytes: &[u8]) -> Result<(), RuntimeError> {
        self.send_copy_then(bytes, || header)
    }

    /// The port's resolved config (name, service, type, QoS).
    pub fn subscriber_count(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory;
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Subscribers currently connected to the port's service.
    pub fn port(&self) -> &ResolvedPort {
        &self.ep.cfg
    }
}

/// Copies `src` into a loaned payload of the same length.
///
/// A frame-sized copy writes around the CPU caches (non-temporal stores):
/// a regular copy of a 2.7 MB frame evicts everything else from the cache
/// of the core doing it, and the subscribers woken right after it (on that
/// core, when a producer and its consumers share one) then start from cold
/// caches. The bytes are for another process anyway, and streaming them
/// skips reading every destination line before writing it.
fn copy_into_shared(dst: &mut [std::mem::MaybeUninit<u8>], src: &[u8]) {
    assert_eq!(dst.len(), src.len());
    #[cfg(target_arch = "x86_64")]
    if src.len() >= NON_TEMPORAL_MIN {
        // SAFETY: both slices are valid for `len` bytes and do not overlap
        // (one is a fresh loan from shared memory).
        unsafe { stream_copy(dst.as_mut_ptr().cast(), src.as_ptr(), src.len()) };
        return;
    }
    // SAFETY: MaybeUninit<u8> has u8's layout; same length, no overlap.
    unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), dst.as_mut_ptr().cast(), src.len()) };
}

/// Below this, a copy fits the caches and a consumer gains from finding it
/// there.
const NON_TEMPORAL_MIN: usize = 256 * 1024;

/// `len` bytes from `src` to `dst` with SSE2 streaming stores (baseline on
/// x86_64), then a store fence so the bytes are visible before the sample's
/// release store publishes it.
#[cfg(target_arch = "x86_64")]
unsafe fn stream_copy(dst: *mut u8, src: *const u8, len: usize) {
    use std::arch::x86_64::{__m128i, _mm_loadu_si128, _mm_sfence, _mm_stream_si128};
    unsafe {
        // Up to the first 16-byte aligned destination address.
        let head = dst.align_offset(16).min(len);
        std::ptr::copy_nonoverlapping(src, dst, head);
        let mut i = head;
        while i + 64 <= len {
            let s = src.add(i) as *const __m128i;
            let d = dst.add(i) as *mut __m128i;
            let (a, b, c, e) = (
                _mm_loadu_si128(s),
                _mm_loadu_si128(s.add(1)),
                _mm_loadu_si128(s.add(2)),
                _mm_loadu_si128(s.add(3)),
            );
            _mm_stream_si128(d, a);
            _mm_stream_si128(d.add(1), b);
            _mm_stream_si128(d.add(2), c);
            _mm_stream_si128(d.add(3), e);
            i += 64;
        }
        std::ptr::copy_nonoverlapping(src.add(i), dst.add(i), len - i);
        _mm_sfence();
    }
}

/// Receives byte slices with a typed header `H`, without copying them.
pub struct SliceInput<'rt, H: PortMessage + Default> {
    ep: Endpoint<'rt>,
    service: PubSubFactory<Ipc, [u8], H>,
    subscriber: Subscriber<Ipc, [u8], H>,
    listener: Listener<Ipc>,
    gaps: GapCounter,
    skew_reported: Cell<bool>,
}

/// A received slice: header and payload both still in shared memory.
pub type SliceSample<H> = Sample<Ipc, [u8], H>;

impl<H: PortMessage + Default> SliceInput<'_, H> {
    /// The next sample (borrowed from shared memory until dropped).
    /// Samples of another layout version, or whose payload is shorter than
    /// the header says, are dropped and counted.
    pub fn receive(&self) -> Result<Option<SliceSample<H>>, RuntimeError> {
        loop {
            let Some(sample) = self
                .subscriber
                .receive()
                .map_err(|e| self.ep.err(format!("cannot receive: {e:?}")))?
            else {
                return Ok(None);
            };
            let header = *sample.user_header();
            if self.ep.admit(&header, &self.gaps, &self.skew_reported) {
                return Ok(Some(sample));
            }
        }
    }

    /// Publishers connected right now (is the producer up?).
    pub fn publisher_count(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory;
        self.service.dynamic_config().number_of_publishers()
    }

    /// The port's resolved config (name, service, type, QoS).
    pub fn listener(&self) -> &Listener<Ipc> {
        &self.listener
    }

    /// The listener that fires when a message arrives, for [`Runtime::wait`](crate::Runtime::wait).
    pub fn port(&self) -> &ResolvedPort {
        &self.ep.cfg
    }
}

impl Runtime {
    fn endpoint(
        &self,
        port: &str,
        outputs: bool,
        ty: PortType,
    ) -> Result<Endpoint<'_>, RuntimeError> {
        let cfg = self.port_config(port, outputs)?.clone();
        check_type(self, &cfg, ty)?;
        Ok(Endpoint { rt: self, cfg })
    }

    /// Opens output `port` for fixed-size messages `T`.
    pub fn output<T: PortMessage>(&self, port: &str) -> Result<Output<'_, T>, RuntimeError> {
        let ep = self.endpoint(port, true, T::PORT_TYPE)?;
        let service = qos!(
            self.node
                .service_builder(&ep.service_name("")?)
                .publish_subscribe::<T>(),
            ep.cfg
        )
        .open_or_create()
        .map_err(|e| ep.open_error(e, T::TYPE_NAME))?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| ep.err(format!("cannot create the publisher: {e:?}")))?;
        let notifier = ep
            .event()?
            .notifier_builder()
            .create()
            .map_err(|e| ep.err(format!("cannot create the notifier: {e:?}")))?;
        Ok(Output {
            ep,
            service,
            publisher,
            notifier,
        })
    }

    /// Opens input `port` for fixed-size messages `T`.
    pub fn input<T: PortMessage>(&self, port: &str) -> Result<Input<'_, T>, RuntimeError> {
        let ep = self.endpoint(port, false, T::PORT_TYPE)?;
        let service = qos!(
            self.node
                .service_builder(&ep.service_name("")?)
                .publish_subscribe::<T>(),
            ep.cfg
        )
        .open_or_create()
        .map_err(|e| ep.open_error(e, T::TYPE_NAME))?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(ep.cfg.queue_depth)
            .create()
            .map_err(|e| ep.err(format!("cannot create the subscriber: {e:?}")))?;
        let listener = ep
            .event()?
            .listener_builder()
            .create()
            .map_err(|e| ep.err(format!("cannot create the listener: {e:?}")))?;
        Ok(Input {
            ep,
            service,
            subscriber,
            listener,
            gaps: GapCounter::default(),
            skew_reported: false.into(),
        })
    }

    /// Opens output `port` for slices with header `H`.
    pub fn slice_output<H: PortMessage + Default>(
        &self,
        port: &str,
    ) -> Result<SliceOutput<'_, H>, RuntimeError> {
        let ep = self.endpoint(port, true, H::PORT_TYPE)?;
        let service = qos!(
            self.node
                .service_builder(&ep.service_name("")?)
                .publish_subscribe::<[u8]>()
                .user_header::<H>(),
            ep.cfg
        )
        .open_or_create()
        .map_err(|e| ep.open_error(e, H::TYPE_NAME))?;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(ep.cfg.max_bytes as usize)
            // Static: a payload over max_bytes is an error, not a silent
            // reallocation of the shared-memory segment.
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(2)
            .create()
            .map_err(|e| ep.err(format!("cannot create the publisher: {e:?}")))?;
        let notifier = ep
            .event()?
            .notifier_builder()
            .create()
            .map_err(|e| ep.err(format!("cannot create the notifier: {e:?}")))?;
        Ok(SliceOutput {
            ep,
            service,
            publisher,
            notifier,
        })
    }

    /// Opens input `port` for slices with header `H`.
    pub fn slice_input<H: PortMessage + Default>(
        &self,
        port: &str,
    ) -> Result<SliceInput<'_, H>, RuntimeError> {
        let ep = self.endpoint(port, false, H::PORT_TYPE)?;
        let service = qos!(
            self.node
                .service_builder(&ep.service_name("")?)
                .publish_subscribe::<[u8]>()
                .user_header::<H>(),
            ep.cfg
        )
        .open_or_create()
        .map_err(|e| ep.open_error(e, H::TYPE_NAME))?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(ep.cfg.queue_depth)
            .create()
            .map_err(|e| ep.err(format!("cannot create the subscriber: {e:?}")))?;
        let listener = ep
            .event()?
            .listener_builder()
            .create()
            .map_err(|e| ep.err(format!("cannot create the listener: {e:?}")))?;
        Ok(SliceInput {
            ep,
            service,
            subscriber,
            listener,
            gaps: GapCounter::default(),
            skew_reported: false.into(),
        })
    }
}

/// Names of received slice samples, for nodes that spell the types out.
pub mod sample_types {
    use super::*;
    /// A received frame: header and pixels in shared memory.
    pub type Frame = SliceSample<FrameHeader>;
    /// A received calibration result: header and document in shared memory.
    pub type Result = SliceSample<ResultHeader>;
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::MaybeUninit;

    /// Every length and misalignment around the streaming path's edges
    /// (head to 16 bytes, 64-byte body, tail) copies exactly.
    #[test]
    fn copies_into_shared_memory_exactly() {
        let src: Vec<u8> = (0..NON_TEMPORAL_MIN * 2 + 200)
            .map(|i| (i * 31 % 251) as u8)
            .collect();
        let mut dst = vec![MaybeUninit::new(0u8); src.len() + 32];
        for len in [
            0,
            1,
            63,
            4096,
            NON_TEMPORAL_MIN - 1,
            NON_TEMPORAL_MIN,
            NON_TEMPORAL_MIN + 77,
            NON_TEMPORAL_MIN * 2 + 200,
        ] {
            for offset in [0, 1, 7, 15, 16, 31] {
                let d = &mut dst[offset..offset + len];
                d.iter_mut().for_each(|b| *b = MaybeUninit::new(0xAA));
                copy_into_shared(d, &src[..len]);
                let got: Vec<u8> = d.iter().map(|b| unsafe { b.assume_init() }).collect();
                assert!(got == src[..len], "len {len} offset {offset}");
            }
        }
    }
}
