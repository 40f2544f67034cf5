//! The kernel device layer: V4L2 single-planar capture with mmap streaming,
//! over nine ioctls (`QUERYCAP`, `S_FMT`, `S_PARM`, `REQBUFS`, `QUERYBUF`,
//! `QBUF`, `DQBUF`, `STREAMON`, `STREAMOFF`) through `libc`.
//!
//! Key design decision: a hand-written layer instead of the `v4l` crate.
//! `v4l`'s `v4l2-sys-mit` runs bindgen at build time (libclang on every
//! developer machine and in CI, and minutes of build on the 2-core machines)
//! for the nine calls and five structs above; here the structs are written
//! from `linux/videodev2.h` (x86_64/aarch64 LP64 layout) and their sizes are
//! checked at compile time against the sizes encoded in the kernel's ioctl
//! numbers, so a layout slip does not build. Not evaluated for lack of
//! time: the pure-Rust `linuxvideo` crate.
//!
//! The device is opened non-blocking: `DQBUF` answers `EAGAIN` when no
//! frame is ready, and the capture loop waits in `poll(2)` on the fd.

use std::ffi::CString;
use std::io;
use std::os::fd::RawFd;

use crate::device::{Device, DeviceError, DeviceLayer, DriverFrame, Negotiated, Request};

const BUF_TYPE_VIDEO_CAPTURE: u32 = 1;
const MEMORY_MMAP: u32 = 1;
const FIELD_NONE: u32 = 1;
const CAP_VIDEO_CAPTURE: u32 = 0x0000_0001;
const CAP_STREAMING: u32 = 0x0400_0000;
const CAP_DEVICE_CAPS: u32 = 0x8000_0000;

#[repr(C)]
#[derive(Clone, Copy)]
struct Capability {
    driver: [u8; 16],
    card: [u8; 32],
    bus_info: [u8; 32],
    version: u32,
    capabilities: u32,
    device_caps: u32,
    reserved: [u32; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Default)]
struct PixFormat {
    width: u32,
    height: u32,
    pixelformat: u32,
    field: u32,
    bytesperline: u32,
    sizeimage: u32,
    colorspace: u32,
    private: u32,
    flags: u32,
    ycbcr_enc: u32,
    quantization: u32,
    xfer_func: u32,
}

/// `struct v4l2_format`: the union holds pointers, so it sits at offset 8.
#[repr(C)]
#[derive(Clone, Copy)]
struct Format {
    type_: u32,
    _pad: u32,
    pix: PixFormat,
    _rest: [u8; 200 - 48],
}

#[repr(C)]
#[derive(Clone, Copy, Default)]
struct RequestBuffers {
    count: u32,
    type_: u32,
    memory: u32,
    capabilities: u32,
    flags: u8,
    reserved: [u8; 3],
}

#[repr(C)]
#[derive(Clone, Copy, Default)]
struct Timecode {
    type_: u32,
    flags: u32,
    frames: u8,
    seconds: u8,
    minutes: u8,
    hours: u8,
    userbits: [u8; 4],
}

#[repr(C)]
#[derive(Clone, Copy)]
struct Buffer {
    index: u32,
    type_: u32,
    bytesused: u32,
    flags: u32,
    field: u32,
    timestamp: libc::timeval,
    timecode: Timecode,
    sequence: u32,
    memory: u32,
    /// `m.offset` for mmap buffers (a union with a pointer: 8 bytes).
    m: u64,
    length: u32,
    reserved2: u32,
    request_fd: u32,
}

#[repr(C)]
#[derive(Clone, Copy)]
struct StreamParm {
    type_: u32,
    capability: u32,
    capturemode: u32,
    timeperframe_num: u32,
    timeperframe_den: u32,
    extendedmode: u32,
    readbuffers: u32,
    reserved: [u32; 4],
    _rest: [u8; 200 - 40],
}

const fn iowr(nr: u64, size: usize) -> u64 {
    (3 << 30) | ((size as u64) << 16) | ((b'V' as u64) << 8) | nr
}
const fn ior(nr: u64, size: usize) -> u64 {
    (2 << 30) | ((size as u64) << 16) | ((b'V' as u64) << 8) | nr
}
const fn iow(nr: u64, size: usize) -> u64 {
    (1 << 30) | ((size as u64) << 16) | ((b'V' as u64) << 8) | nr
}

const VIDIOC_QUERYCAP: u64 = ior(0, std::mem::size_of::<Capability>());
const VIDIOC_S_FMT: u64 = iowr(5, std::mem::size_of::<Format>());
const VIDIOC_REQBUFS: u64 = iowr(8, std::mem::size_of::<RequestBuffers>());
const VIDIOC_QUERYBUF: u64 = iowr(9, std::mem::size_of::<Buffer>());
const VIDIOC_QBUF: u64 = iowr(15, std::mem::size_of::<Buffer>());
const VIDIOC_DQBUF: u64 = iowr(17, std::mem::size_of::<Buffer>());
const VIDIOC_STREAMON: u64 = iow(18, std::mem::size_of::<libc::c_int>());
const VIDIOC_STREAMOFF: u64 = iow(19, std::mem::size_of::<libc::c_int>());
const VIDIOC_S_PARM: u64 = iowr(22, std::mem::size_of::<StreamParm>());

// The kernel's own numbers (linux/videodev2.h on LP64): a struct of the
// wrong size gives another number and the build fails here.
#[cfg(target_pointer_width = "64")]
const _: () = {
    assert!(VIDIOC_QUERYCAP == 0x8068_5600);
    assert!(VIDIOC_S_FMT == 0xc0d0_5605);
    assert!(VIDIOC_REQBUFS == 0xc014_5608);
    assert!(VIDIOC_QUERYBUF == 0xc058_5609);
    assert!(VIDIOC_QBUF == 0xc058_560f);
    assert!(VIDIOC_DQBUF == 0xc058_5611);
    assert!(VIDIOC_STREAMON == 0x4004_5612);
    assert!(VIDIOC_STREAMOFF == 0x4004_5613);
    assert!(VIDIOC_S_PARM == 0xc0cc_5616);
};

fn zeroed<T: Copy>() -> T {
    // SAFETY: only used for the plain-data V4L2 structs above, for which
    // all-zero bytes are a valid (and the documented initial) value.
    unsafe { std::mem::zeroed() }
}

/// `ioctl(fd, request, arg)`, retried on EINTR.
fn xioctl<T>(fd: RawFd, request: u64, arg: &mut T) -> io::Result<()> {
    loop {
        // SAFETY: `arg` is a live, exclusively borrowed struct of the size
        // the request number encodes (checked at compile time above).
        let r = unsafe { libc::ioctl(fd, request as _, arg as *mut T) };
        if r != -1 {
            return Ok(());
        }
        let e = io::Error::last_os_error();
        if e.kind() != io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
}

/// Opens `/dev/video*` devices through the kernel.
#[derive(Debug, Default)]
pub struct KernelLayer;

struct Mapping {
    ptr: *mut libc::c_void,
    len: usize,
}

/// A streaming V4L2 device.
struct KernelDevice {
    path: String,
    fd: RawFd,
    format: Negotiated,
    buffers: Vec<Mapping>,
    streaming: bool,
}

impl DeviceLayer for KernelLayer {
    fn open(&mut self, path: &str, request: &Request) -> Result<Box<dyn Device>, DeviceError> {
        let cpath = CString::new(path).map_err(|_| DeviceError::Unsupported {
            path: path.to_string(),
            reason: "the path holds a NUL byte".into(),
        })?;
        // SAFETY: a NUL-terminated path we own.
        let fd = unsafe {
            libc::open(
                cpath.as_ptr(),
                libc::O_RDWR | libc::O_NONBLOCK | libc::O_CLOEXEC,
            )
        };
        if fd < 0 {
            return Err(DeviceError::from_io(
                path,
                "open",
                io::Error::last_os_error(),
            ));
        }
        let mut dev = KernelDevice {
            path: path.to_string(),
            fd,
            format: Negotiated {
                width: 0,
                height: 0,
                fourcc: 0,
                bytes_per_line: 0,
                interval: (0, 0),
            },
            buffers: Vec::new(),
            streaming: false,
        };
        dev.start(request)?; // on error `dev` drops: unmapped and closed
        Ok(Box::new(dev))
    }
}

impl KernelDevice {
    fn err(&self, what: &'static str, e: io::Error) -> DeviceError {
        DeviceError::from_io(&self.path, what, e)
    }

    fn start(&mut self, request: &Request) -> Result<(), DeviceError> {
        let mut cap: Capability = zeroed();
        xioctl(self.fd, VIDIOC_QUERYCAP, &mut cap).map_err(|e| self.err("VIDIOC_QUERYCAP", e))?;
        let caps = if cap.capabilities & CAP_DEVICE_CAPS != 0 {
            cap.device_caps
        } else {
            cap.capabilities
        };
        if caps & CAP_VIDEO_CAPTURE == 0 || caps & CAP_STREAMING == 0 {
            return Err(DeviceError::Unsupported {
                path: self.path.clone(),
                reason: "not a video capture device with streaming I/O (a metadata node? try the next /dev/video*)".into(),
            });
        }

        let mut fmt: Format = zeroed();
        fmt.type_ = BUF_TYPE_VIDEO_CAPTURE;
        fmt.pix.width = request.width;
        fmt.pix.height = request.height;
        fmt.pix.pixelformat = request.format.fourcc();
        fmt.pix.field = FIELD_NONE;
        xioctl(self.fd, VIDIOC_S_FMT, &mut fmt).map_err(|e| self.err("VIDIOC_S_FMT", e))?;

        let mut parm: StreamParm = zeroed();
        parm.type_ = BUF_TYPE_VIDEO_CAPTURE;
        parm.timeperframe_num = 1;
        parm.timeperframe_den = request.fps;
        // Not every driver sets the rate; what it answers is reported.
        let interval = match xioctl(self.fd, VIDIOC_S_PARM, &mut parm) {
            Ok(()) => (parm.timeperframe_num, parm.timeperframe_den),
            Err(_) => (0, 0),
        };
        self.format = Negotiated {
            width: fmt.pix.width,
            height: fmt.pix.height,
            fourcc: fmt.pix.pixelformat,
            bytes_per_line: fmt.pix.bytesperline,
            interval,
        };

        let mut req = RequestBuffers {
            count: request.buffers,
            type_: BUF_TYPE_VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            ..Default::default()
        };
        xioctl(self.fd, VIDIOC_REQBUFS, &mut req).map_err(|e| self.err("VIDIOC_REQBUFS", e))?;
        if req.count < 2 {
            return Err(DeviceError::Unsupported {
                path: self.path.clone(),
                reason: format!("the driver gave {} mmap buffers (need 2)", req.count),
            });
        }
        for index in 0..req.count {
            let mut buf = self.empty_buffer();
            buf.index = index;
            xioctl(self.fd, VIDIOC_QUERYBUF, &mut buf)
                .map_err(|e| self.err("VIDIOC_QUERYBUF", e))?;
            // SAFETY: maps the driver's buffer `index` at the offset it gave;
            // unmapped in Drop.
            let ptr = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    buf.length as usize,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    self.fd,
                    buf.m as libc::off_t,
                )
            };
            if ptr == libc::MAP_FAILED {
                return Err(self.err("mmap", io::Error::last_os_error()));
            }
            self.buffers.push(Mapping {
                ptr,
                len: buf.length as usize,
            });
            xioctl(self.fd, VIDIOC_QBUF, &mut buf).map_err(|e| self.err("VIDIOC_QBUF", e))?;
        }
        let mut ty: libc::c_int = BUF_TYPE_VIDEO_CAPTURE as libc::c_int;
        xioctl(self.fd, VIDIOC_STREAMON, &mut ty).map_err(|e| self.err("VIDIOC_STREAMON", e))?;
        self.streaming = true;
        eprintln!(
            "{}: driver `{}` card `{}`",
            self.path,
            cstr(&cap.driver),
            cstr(&cap.card)
        );
        Ok(())
    }

    fn empty_buffer(&self) -> Buffer {
        let mut b: Buffer = zeroed();
        b.type_ = BUF_TYPE_VIDEO_CAPTURE;
        b.memory = MEMORY_MMAP;
        b
    }
}

fn cstr(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

impl Device for KernelDevice {
    fn format(&self) -> Negotiated {
        self.format
    }

    fn poll_fd(&self) -> Option<RawFd> {
        Some(self.fd)
    }

    fn dequeue(&mut self, f: &mut dyn FnMut(DriverFrame<'_>)) -> Result<bool, DeviceError> {
        let mut buf = self.empty_buffer();
        if let Err(e) = xioctl(self.fd, VIDIOC_DQBUF, &mut buf) {
            if e.kind() == io::ErrorKind::WouldBlock {
                return Ok(false);
            }
            return Err(self.err("VIDIOC_DQBUF", e));
        }
        let Some(map) = self.buffers.get(buf.index as usize) else {
            return Err(DeviceError::Unsupported {
                path: self.path.clone(),
                reason: format!("the driver returned unknown buffer {}", buf.index),
            });
        };
        let used = (buf.bytesused as usize).min(map.len);
        // SAFETY: the mapping is `map.len` bytes, alive until Drop, and the
        // driver does not write a buffer between DQBUF and our QBUF.
        let bytes = unsafe { std::slice::from_raw_parts(map.ptr as *const u8, used) };
        let ts = buf.timestamp;
        f(DriverFrame {
            bytes,
            sequence: buf.sequence,
            timestamp_ns: (ts.tv_sec as u64)
                .saturating_mul(1_000_000_000)
                .saturating_add(ts.tv_usec as u64 * 1_000),
        });
        xioctl(self.fd, VIDIOC_QBUF, &mut buf).map_err(|e| self.err("VIDIOC_QBUF", e))?;
        Ok(true)
    }
}

impl Drop for KernelDevice {
    fn drop(&mut self) {
        if self.streaming {
            let mut ty: libc::c_int = BUF_TYPE_VIDEO_CAPTURE as libc::c_int;
            let _ = xioctl(self.fd, VIDIOC_STREAMOFF, &mut ty);
        }
        for m in &self.buffers {
            // SAFETY: mapped in `start` with this length.
            unsafe { libc::munmap(m.ptr, m.len) };
        }
        // SAFETY: our fd, closed once.
        unsafe { libc::close(self.fd) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_device_is_gone_not_a_panic() {
        let req = Request {
            width: 640,
            height: 480,
            format: crate::device::SourceFormat::Yuyv,
            fps: 30,
            buffers: 4,
        };
        match KernelLayer.open("/dev/video-rigcal-none", &req) {
            Err(DeviceError::Gone { .. }) => {}
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("opened a device that does not exist"),
        }
        // Not a V4L2 device at all: a clear error, no panic.
        let e = KernelLayer.open("/dev/null", &req).err().unwrap();
        println!("{e}");
    }
}
