//! An input opened by the type `pipeline.toml` gives it, for nodes that
//! take several kinds of message (the solver, the recorder).

use iceoryx2::port::listener::Listener;
use rigcal_messages::*;
use rigcal_pipeline::PortType;

use crate::{Input, Ipc, Runtime, RuntimeError, SliceInput};

/// One of a node's inputs, whatever it carries.
pub enum AnyInput<'rt> {
    /// A `Frame` port.
    Frame(SliceInput<'rt, FrameHeader>),
    /// A `CalibrationResult` port.
    Result(SliceInput<'rt, ResultHeader>),
    /// A `Corners` port.
    Corners(Input<'rt, Corners>),
    /// A `Pose` port.
    Pose(Input<'rt, Pose>),
    /// A `LiftState` port.
    Lift(Input<'rt, LiftState>),
    /// A `Command` port.
    Command(Input<'rt, Command>),
    /// An `Ack` port.
    Ack(Input<'rt, Ack>),
}

/// A message taken from an [`AnyInput`]; frames and results are borrowed
/// from shared memory for the length of the call.
#[derive(Debug, Clone, Copy)]
pub enum Received<'a> {
    /// A frame header and its pixels.
    Frame(&'a FrameHeader, &'a [u8]),
    /// A result header and its document bytes.
    Result(&'a ResultHeader, &'a [u8]),
    /// Corners of one frame.
    Corners(&'a Corners),
    /// A base pose.
    Pose(&'a Pose),
    /// A lift state.
    Lift(&'a LiftState),
    /// A sequencer command.
    Command(&'a Command),
    /// An acknowledgement.
    Ack(&'a Ack),
}

impl Runtime {
    /// Opens every input of this node, each by its configured type, in
    /// configuration order, with its port name.
    pub fn any_inputs(&self) -> Result<Vec<(String, AnyInput<'_>)>, RuntimeError> {
        let mut out = Vec::new();
        for p in &self.config().inputs {
            let port = p.port.as_str();
            let input = match p.ty {
                PortType::Frame => AnyInput::Frame(self.slice_input(port)?),
                PortType::CalibrationResult => AnyInput::Result(self.slice_input(port)?),
                PortType::Corners => AnyInput::Corners(self.input(port)?),
                PortType::Pose => AnyInput::Pose(self.input(port)?),
                PortType::LiftState => AnyInput::Lift(self.input(port)?),
                PortType::Command => AnyInput::Command(self.input(port)?),
                PortType::Ack => AnyInput::Ack(self.input(port)?),
            };
            out.push((p.port.clone(), input));
        }
        Ok(out)
    }
}

impl AnyInput<'_> {
    /// What wakes a wait on this input.
    pub fn listener(&self) -> &Listener<Ipc> {
        match self {
            Self::Frame(i) => i.listener(),
            Self::Result(i) => i.listener(),
            Self::Corners(i) => i.listener(),
            Self::Pose(i) => i.listener(),
            Self::Lift(i) => i.listener(),
            Self::Command(i) => i.listener(),
            Self::Ack(i) => i.listener(),
        }
    }

    /// Hands every waiting message to `f`, in arrival order; returns how
    /// many. Stops at `f`'s first error.
    pub fn drain<E: From<RuntimeError>>(
        &self,
        mut f: impl FnMut(Received<'_>) -> Result<(), E>,
    ) -> Result<usize, E> {
        let mut n = 0;
        macro_rules! each {
            ($input:expr, $m:ident => $received:expr) => {
                while let Some($m) = $input.receive()? {
                    f($received)?;
                    n += 1;
                }
            };
        }
        match self {
            Self::Frame(i) => each!(i, s => Received::Frame(s.user_header(), s.payload())),
            Self::Result(i) => each!(i, s => Received::Result(s.user_header(), s.payload())),
            Self::Corners(i) => each!(i, m => Received::Corners(&m)),
            Self::Pose(i) => each!(i, m => Received::Pose(&m)),
            Self::Lift(i) => each!(i, m => Received::Lift(&m)),
            Self::Command(i) => each!(i, m => Received::Command(&m)),
            Self::Ack(i) => each!(i, m => Received::Ack(&m)),
        }
        Ok(n)
    }
}
