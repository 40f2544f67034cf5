//! The ROS 2 results node: every `CalibrationResult` it receives goes out
//! over zenoh, latched, as the camera's `sensor_msgs/msg/CameraInfo` on
//! `/rigcal/<camera>/camera_info`, and the result's transforms (base to
//! camera, camera to camera from the summary) on `/tf_static` (see
//! `rigcal_ros2::results`). A failed result (`ok = 0`) is reported and
//! publishes nothing; a document that does not parse is reported and
//! skipped. A service: it keeps the latched messages available until the
//! run stops; the files are the `publisher`'s.
//!
//! Key design decision: every new result republishes the whole set (all
//! cameras, one TFMessage with every transform), so the latched
//! `/tf_static` sample is always complete, as tf2's static broadcaster
//! keeps it.

use std::time::Duration;

use rigcal_messages::{ResultHeader, FLAG_SUMMARY};
use rigcal_pipeline::{NodeParams, PortType};
use rigcal_ros2::results::{self, ResultMessages, ResultPublisher};
use rigcal_ros2::{Ros2Node, TypeHashes, ZenohNodeError};
use rigcal_runtime::{Runtime, Wake};

/// Why the node stopped (the error of every zenoh-speaking node).
pub type Ros2PublisherError = ZenohNodeError;

/// Runs the node until it is asked to stop.
pub fn run(rt: Runtime) -> Result<(), Ros2PublisherError> {
    let NodeParams::Ros2Publisher(p) = &rt.config().params else {
        return Err(ZenohNodeError::config(
            rt.node_id(),
            "is not a ros2-publisher node",
        ));
    };
    let p = p.clone();
    let node = Ros2Node::open(
        &p.zenoh,
        p.domain,
        &p.node_name,
        TypeHashes::with_overrides(&p.type_hashes)?,
    )?;
    let mut publisher = ResultPublisher::new(&node)?;
    let mut inputs = Vec::new();
    for port in rt.config().inputs.clone() {
        if port.ty == PortType::CalibrationResult {
            inputs.push(rt.slice_input::<ResultHeader>(&port.port)?);
        }
    }
    rt.report_ready();
    eprintln!(
        "ros2-publisher: ROS 2 domain {} as `{}`, zenoh id {}",
        p.domain,
        p.node_name,
        node.session().zid()
    );
    let mut messages = ResultMessages::default();
    let listeners: Vec<_> = inputs.iter().map(|i| i.listener()).collect();
    loop {
        // Asked to stop: what already arrived is still published (the
        // results come at the very end of a run, just before the stop).
        let stopping = rt.wait(&listeners, Duration::from_millis(100))? == Wake::Stop;
        let mut changed = false;
        for input in &inputs {
            while let Some(sample) = input.receive()? {
                let h: ResultHeader = *sample.user_header();
                if h.is_end_of_stream() || h.is_progress() {
                    continue;
                }
                let camera = h.camera_id.as_str().to_string();
                if h.ok == 0 {
                    eprintln!(
                        "ros2-publisher: camera `{camera}` has no result ({}): nothing published for it",
                        String::from_utf8_lossy(sample.payload()).trim()
                    );
                    continue;
                }
                let r = if h.flags & FLAG_SUMMARY != 0 {
                    results::from_summary(&mut messages, sample.payload(), &p.base_frame)
                } else {
                    results::from_document(
                        &mut messages,
                        &camera,
                        h.seq,
                        h.stamp_ns,
                        sample.payload(),
                        &p.base_frame,
                    )
                };
                match r {
                    Ok(()) => changed = true,
                    Err(e) => eprintln!("ros2-publisher: {e}: skipped"),
                }
            }
        }
        if changed {
            match publisher.publish(&messages, rt.now_ns()) {
                Ok(()) => eprintln!(
                    "ros2-publisher: published {} CameraInfo ({}) and {} transforms on /tf_static, latched",
                    messages.cameras.len(),
                    messages
                        .cameras
                        .iter()
                        .map(|(c, _)| results::camera_info_topic(c))
                        .collect::<Vec<_>>()
                        .join(", "),
                    messages.transforms.len()
                ),
                Err(e) => eprintln!("ros2-publisher: {e}"),
            }
        }
        rt.report_status(
            &format!("{} cameras published", messages.cameras.len()),
            false,
        );
        if stopping {
            break;
        }
    }
    drop(publisher);
    // Closing flushes what is still queued for the subscribers.
    node.close();
    rt.report_status("stopped", true);
    Ok(())
}
