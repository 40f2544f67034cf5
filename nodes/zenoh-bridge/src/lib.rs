//! A pipeline edge over zenoh: `zenoh-tx` (iceoryx2 to zenoh) and
//! `zenoh-rx` (zenoh to iceoryx2), the halves the launcher inserts for an
//! input with `transport = "zenoh"`.
//!
//! Contract: every message of the edge crosses exactly once and unchanged,
//! in order: zenoh over TCP is reliable and the publisher blocks instead
//! of dropping (`CongestionControl::Block`); the tx side reads nothing from
//! iceoryx2 until the rx side's subscriber matches, so nothing is put
//! before anyone hears it; the rx side waits for its consumers before its
//! first send. A message goes on `<key>/<iceoryx2 type name>` (so two
//! builds with other layouts never match) as the wire value's bytes (slice
//! types: the header's bytes, then the payload), with the tx side's
//! receive time (i64 LE ns since the Unix epoch) as its attachment; the rx
//! side prints the median and p90 of the latency the bridge adds when it
//! stops. A message of another type or size, or without that attachment,
//! is reported and dropped, and the node keeps running; a vanished peer is
//! zenoh's to reconnect.
//!
//! Key design decision: bytes, not CDR. The codec of the recording crate
//! has no end-of-stream markers (the end of a file ends a stream), but an
//! edge must carry them; the wire types are `repr(C)` plain data without
//! pointers, so their bytes are the value on any host of the same build.

use std::time::Duration;

use rigcal_messages::{
    Ack, Command, Corners, FrameHeader, LiftState, Pose, ResultHeader, WireType,
};
use rigcal_pipeline::{NodeParams, PortType};
use rigcal_ros2::session::open_session;
use rigcal_ros2::{Ros2Error, ZenohNodeError};
use rigcal_runtime::{PortMessage, Runtime, RuntimeError, Wake};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Why a bridge stopped (the error of every zenoh-speaking node).
pub type BridgeError = ZenohNodeError;

fn zerr<'k>(what: &'static str, key: &'k str) -> impl FnOnce(zenoh::Error) -> BridgeError + 'k {
    move |e| {
        Ros2Error::Zenoh {
            what,
            key: key.to_string(),
            why: e.to_string(),
        }
        .into()
    }
}

fn now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// The bytes of a plain wire value.
fn bytes_of<T: Copy + WireType>(v: &T) -> &[u8] {
    // SAFETY: wire types are `repr(C)` plain data (ZeroCopySend: no
    // pointers, every field an integer, float or array of them, padding
    // spelled out as `_reserved` fields), so all size_of::<T>() bytes are
    // initialized and reading them is sound.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// A wire value from exactly `size_of::<T>()` bytes.
fn value_of<T: Copy + WireType>(b: &[u8]) -> Option<T> {
    (b.len() == std::mem::size_of::<T>()).then(|| {
        // SAFETY: the length matches and every bit pattern is a valid
        // value of these plain-data types (codes are raw u32s, checked by
        // their readers); read_unaligned needs no alignment.
        unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<T>()) }
    })
}

/// Declares the tx side's publisher and waits (until stopped) for the rx
/// side to match; `None` when asked to stop first.
fn tx_publisher(
    rt: &Runtime,
    session: &zenoh::Session,
    base: &str,
    key: String,
) -> Result<Option<TxSide>, BridgeError> {
    let alive = format!("{base}/tx");
    let token = session
        .liveliness()
        .declare_token(alive.clone())
        .wait()
        .map_err(zerr("liveliness token", &alive))?;
    let publisher = session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(zerr("publisher", &key))?;
    rt.report_ready();
    eprintln!(
        "zenoh-tx: {key}: zenoh id {}, waiting for the rx side",
        session.zid()
    );
    loop {
        let matched = publisher
            .matching_status()
            .wait()
            .map_err(zerr("matching status", &key))?
            .matching();
        if matched {
            eprintln!("zenoh-tx: {key}: the rx side is there; bridging");
            return Ok(Some(TxSide {
                publisher,
                _token: token,
            }));
        }
        rt.report_status("waiting for the rx side", false);
        if rt.wait(&[], Duration::from_millis(20))? == Wake::Stop {
            return Ok(None);
        }
    }
}

/// The tx side's publisher and the liveliness token that tells the rx side
/// it is there (`<key>/tx`).
struct TxSide {
    publisher: zenoh::pubsub::Publisher<'static>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// Bridges one input: every message read from iceoryx2 goes out on `key`
/// (`bytes` turns it into the bytes that cross), until the node is stopped.
fn tx_loop<M>(
    rt: &Runtime,
    session: &zenoh::Session,
    base: &str,
    key: String,
    listener: &iceoryx2::port::listener::Listener<rigcal_runtime::Ipc>,
    mut next: impl FnMut() -> Result<Option<M>, RuntimeError>,
    bytes: impl Fn(&M) -> Vec<u8>,
) -> Result<(), BridgeError> {
    let Some(side) = tx_publisher(rt, session, base, key.clone())? else {
        return Ok(());
    };
    let mut sent = 0u64;
    loop {
        while let Some(m) = next()? {
            let t = now_ns().to_le_bytes().to_vec();
            side.publisher
                .put(bytes(&m))
                .attachment(t)
                .wait()
                .map_err(zerr("put", &key))?;
            sent += 1;
        }
        rt.report_status(&format!("{sent} bridged"), false);
        if rt.wait(&[listener], Duration::from_millis(100))? == Wake::Stop {
            break;
        }
    }
    eprintln!("zenoh-tx: {key}: {sent} messages bridged");
    Ok(())
}

/// The tx half of a fixed-size message type.
fn tx_typed<T: PortMessage>(
    rt: &Runtime,
    session: &zenoh::Session,
    base: &str,
    port: &str,
) -> Result<(), BridgeError> {
    let input = rt.input::<T>(port)?;
    let key = format!("{base}/{}", T::TYPE_NAME);
    tx_loop(
        rt,
        session,
        base,
        key,
        input.listener(),
        || input.receive(),
        |v| bytes_of(v).to_vec(),
    )
}

/// The tx half of a header-plus-payload type: the header's bytes, then the
/// payload.
fn tx_slice<H: PortMessage + Default>(
    rt: &Runtime,
    session: &zenoh::Session,
    base: &str,
    port: &str,
) -> Result<(), BridgeError> {
    let input = rt.slice_input::<H>(port)?;
    let key = format!("{base}/{}", H::TYPE_NAME);
    tx_loop(
        rt,
        session,
        base,
        key,
        input.listener(),
        || input.receive(),
        |sample| {
            let mut b = bytes_of(sample.user_header()).to_vec();
            b.extend_from_slice(sample.payload());
            b
        },
    )
}

/// Latencies the bridge added, ns.
#[derive(Default)]
struct Latency(Vec<i64>);

impl Latency {
    fn report(&mut self, key: &str) {
        if self.0.is_empty() {
            eprintln!("zenoh-rx: {key}: 0 messages bridged");
            return;
        }
        self.0.sort_unstable();
        let q = |f: f64| self.0[((self.0.len() - 1) as f64 * f).round() as usize] as f64 / 1e3;
        eprintln!(
            "zenoh-rx: {key}: {} messages bridged; added latency (tx receive to rx send) median {:.1} us, p90 {:.1} us, max {:.1} us",
            self.0.len(),
            q(0.5),
            q(0.9),
            q(1.0)
        );
    }
}

/// One received sample: its bytes and the tx side's time, or why it is dropped.
fn sample_bytes(sample: &zenoh::sample::Sample, want_key: &str) -> Result<(Vec<u8>, i64), String> {
    let key = sample.key_expr().as_str();
    if key != want_key {
        return Err(format!(
            "a message on {key}, not {want_key} (another message type or rigcal build on the other side): dropped"
        ));
    }
    let t = sample
        .attachment()
        .map(|a| a.to_bytes().into_owned())
        .and_then(|a| a.try_into().ok())
        .map(i64::from_le_bytes)
        .ok_or_else(|| {
            format!("a message on {key} without the bridge's 8-byte time attachment: dropped")
        })?;
    Ok((sample.payload().to_bytes().into_owned(), t))
}

fn rx_loop(
    rt: &Runtime,
    session: &zenoh::Session,
    base: &str,
    key: String,
    mut send: impl FnMut(&[u8]) -> Result<Result<(), String>, RuntimeError>,
) -> Result<(), BridgeError> {
    // Everything under the edge's key, so a message of another type (the
    // other side a different build) is heard and reported, not missed.
    let all = format!("{base}/**");
    let sub = session
        .declare_subscriber(all.clone())
        .wait()
        .map_err(zerr("subscriber", &all))?;
    let alive = format!("{base}/tx");
    let tx_side = session
        .liveliness()
        .declare_subscriber(alive.clone())
        .history(true)
        .wait()
        .map_err(zerr("liveliness subscriber", &alive))?;
    rt.report_ready();
    eprintln!(
        "zenoh-rx: {key}: zenoh id {}, waiting for the tx side",
        session.zid()
    );
    let mut latency = Latency::default();
    let mut dropped = 0u64;
    loop {
        if rt.wait(&[], Duration::ZERO)? == Wake::Stop {
            break;
        }
        while let Ok(Some(token)) = tx_side.try_recv() {
            match token.kind() {
                zenoh::sample::SampleKind::Put => {
                    eprintln!("zenoh-rx: {key}: the tx side is there")
                }
                zenoh::sample::SampleKind::Delete => eprintln!(
                    "zenoh-rx: {key}: the tx side is gone (its process or the link to its host); waiting for it to come back"
                ),
            }
        }
        let Ok(Some(sample)) = sub.recv_timeout(Duration::from_millis(20)) else {
            continue;
        };
        match sample_bytes(&sample, &key) {
            Err(why) => {
                dropped += 1;
                eprintln!("zenoh-rx: {why}");
            }
            Ok((bytes, t0)) => match send(&bytes)? {
                Ok(()) => latency.0.push(now_ns() - t0),
                Err(why) => {
                    dropped += 1;
                    eprintln!("zenoh-rx: {key}: {why}: dropped");
                }
            },
        }
        rt.report_status(
            &format!("{} bridged, {dropped} dropped", latency.0.len()),
            false,
        );
    }
    latency.report(&key);
    Ok(())
}

/// Waits (once, before the first send) for the output's consumers, so the
/// first messages are not sent before anyone reads them.
fn await_consumers_once(waited: &mut bool, ready: impl FnOnce(Duration) -> bool) {
    if !*waited {
        *waited = true;
        if !ready(Duration::from_secs(10)) {
            eprintln!("zenoh-rx: not every consumer connected within 10 s; sending anyway");
        }
    }
}

/// The rx half of a fixed-size message type.
fn rx_typed<T: PortMessage>(
    rt: &Runtime,
    session: &zenoh::Session,
    base: &str,
    port: &str,
) -> Result<(), BridgeError> {
    let out = rt.output::<T>(port)?;
    let key = format!("{base}/{}", T::TYPE_NAME);
    let mut waited = false;
    rx_loop(rt, session, base, key, |b| {
        await_consumers_once(&mut waited, |t| out.await_consumers(t));
        match value_of::<T>(b) {
            Some(v) => out.send(v).map(Ok),
            None => Ok(Err(format!(
                "{} bytes, not the {} of {}",
                b.len(),
                std::mem::size_of::<T>(),
                T::TYPE_NAME
            ))),
        }
    })
}

/// The rx half of a header-plus-payload type.
fn rx_slice<H: PortMessage + Default>(
    rt: &Runtime,
    session: &zenoh::Session,
    base: &str,
    port: &str,
) -> Result<(), BridgeError> {
    let out = rt.slice_output::<H>(port)?;
    let key = format!("{base}/{}", H::TYPE_NAME);
    let n = std::mem::size_of::<H>();
    let mut waited = false;
    rx_loop(rt, session, base, key, |b| {
        await_consumers_once(&mut waited, |t| {
            let t0 = std::time::Instant::now();
            while out.subscriber_count() < out.port().consumers {
                if t0.elapsed() > t {
                    return false;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            true
        });
        match b.get(..n).and_then(value_of::<H>) {
            Some(h) => out.send_copy(h, &b[n..]).map(Ok),
            None => Ok(Err(format!(
                "{} bytes: shorter than the {n}-byte header",
                b.len()
            ))),
        }
    })
}

/// Which half of an edge a node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Half {
    /// iceoryx2 to zenoh: bridges its one input.
    Tx,
    /// zenoh to iceoryx2: bridges to its one output.
    Rx,
}

/// Bridges a half's one port, typed by the port's message type.
macro_rules! bridge {
    ($ty:expr, $typed:ident, $slice:ident, $args:tt) => {
        match $ty {
            PortType::Frame => $slice::<FrameHeader> $args,
            PortType::CalibrationResult => $slice::<ResultHeader> $args,
            PortType::Corners => $typed::<Corners> $args,
            PortType::Pose => $typed::<Pose> $args,
            PortType::LiftState => $typed::<LiftState> $args,
            PortType::Command => $typed::<Command> $args,
            PortType::Ack => $typed::<Ack> $args,
        }
    };
}

/// Runs one half: its params and port checked, its session opened, its
/// port bridged until the node is stopped, the session closed (which
/// flushes what is still queued for the other side).
fn run_half(rt: Runtime, half: Half) -> Result<(), BridgeError> {
    let cfg = rt.config();
    let (key, zenoh, ports, missing) = match (&cfg.params, half) {
        (NodeParams::ZenohTx(p), Half::Tx) => {
            (&p.key, &p.zenoh, &cfg.inputs, "has no input to bridge")
        }
        (NodeParams::ZenohRx(p), Half::Rx) => {
            (&p.key, &p.zenoh, &cfg.outputs, "has no output to bridge to")
        }
        (_, Half::Tx) => {
            return Err(ZenohNodeError::config(
                rt.node_id(),
                "is not a zenoh-tx node",
            ))
        }
        (_, Half::Rx) => {
            return Err(ZenohNodeError::config(
                rt.node_id(),
                "is not a zenoh-rx node",
            ))
        }
    };
    let Some(port) = ports.first() else {
        return Err(ZenohNodeError::config(rt.node_id(), missing));
    };
    let session = open_session(zenoh)?;
    let (key, name) = (key.as_str(), port.port.as_str());
    let r = match half {
        Half::Tx => bridge!(port.ty, tx_typed, tx_slice, (&rt, &session, key, name)),
        Half::Rx => bridge!(port.ty, rx_typed, rx_slice, (&rt, &session, key, name)),
    };
    let _ = session.close().wait();
    r
}

/// Runs a `zenoh-tx` node.
pub fn run_tx(rt: Runtime) -> Result<(), BridgeError> {
    run_half(rt, Half::Tx)
}

/// Runs a `zenoh-rx` node.
pub fn run_rx(rt: Runtime) -> Result<(), BridgeError> {
    run_half(rt, Half::Rx)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_values_cross_as_their_bytes() {
        let p = Pose {
            version: 1,
            frame: 2,
            seq: 3,
            stamp_ns: 4,
            position: [1.0, 2.0, 3.0],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            covariance: [0.5; 36],
        };
        let b = bytes_of(&p).to_vec();
        assert_eq!(value_of::<Pose>(&b), Some(p));
        assert_eq!(value_of::<Pose>(&b[1..]), None);
    }
}
