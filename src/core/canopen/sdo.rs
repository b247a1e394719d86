//! SDO (CiA 301 §7.2.4): the client chainrig's start-up uses, expedited
//! and segmented, both ways; and the server the virtual devices answer
//! with from their object dictionary. Frames and times in, frames and
//! outcomes out.

use crate::core::canopen::od::ObjectDictionary;
use crate::core::frame::Frame;

/// Base of SDO responses, server to client: 0x580 + the server's node id.
pub const SDO_TX_BASE: u32 = 0x580; // server → client
/// Base of SDO requests, client to server: 0x600 + the server's node id.
pub const SDO_RX_BASE: u32 = 0x600; // client → server

/// SDO abort codes chainrig names (CiA 301 table 22).
pub fn abort_text(code: u32) -> &'static str {
    match code {
        0x0503_0000 => "toggle bit not alternated",
        0x0504_0000 => "SDO protocol timed out",
        0x0504_0001 => "client/server command specifier not valid or unknown",
        0x0601_0000 => "unsupported access to an object",
        0x0601_0001 => "attempt to read a write-only object",
        0x0601_0002 => "attempt to write a read-only object",
        0x0602_0000 => "object does not exist in the object dictionary",
        0x0604_0041 => "object cannot be mapped to the PDO",
        0x0604_0042 => {
            "the number and length of the objects to be mapped would exceed the PDO length"
        }
        0x0604_0043 => "general parameter incompatibility",
        0x0606_0000 => "access failed due to a hardware error",
        0x0607_0010 => "data type does not match, length of service parameter does not match",
        0x0607_0012 => "data type does not match, length of service parameter too high",
        0x0607_0013 => "data type does not match, length of service parameter too low",
        0x0609_0011 => "sub-index does not exist",
        0x0609_0030 => "invalid value for parameter",
        0x0609_0031 => "value of parameter written too high",
        0x0609_0032 => "value of parameter written too low",
        0x0800_0000 => "general error",
        0x0800_0020 => "data cannot be transferred or stored to the application",
        0x0800_0021 => "data cannot be transferred or stored because of local control",
        0x0800_0022 => "data cannot be transferred or stored because of the present device state",
        _ => "unknown abort code",
    }
}

fn frame(id: u32, data: [u8; 8], t_ns: u64) -> Frame {
    Frame {
        timestamp_ns: t_ns,
        id,
        dlc: 8,
        data,
        ..Frame::default()
    }
}

fn mux(cs: u8, index: u16, sub: u8) -> [u8; 8] {
    let i = index.to_le_bytes();
    [cs, i[0], i[1], sub, 0, 0, 0, 0]
}

/// What a finished client transfer gave.
#[derive(Debug, Clone, PartialEq)]
pub enum SdoOutcome {
    /// A download finished (empty), or an upload's data.
    Done(Vec<u8>),
    /// The server aborted with this code.
    Abort(u32),
    /// No answer within the client's timeout.
    Timeout,
    /// The server answered something the protocol does not allow here.
    Protocol(String),
}

#[derive(Debug, Clone, PartialEq)]
enum ClientState {
    Idle,
    /// Waiting for the initiate-download answer; then segments if `seg`.
    DownloadInit {
        data: Vec<u8>,
        expedited: bool,
    },
    DownloadSeg {
        data: Vec<u8>,
        pos: usize,
        toggle: bool,
    },
    UploadInit,
    UploadSeg {
        buf: Vec<u8>,
        size: Option<usize>,
        toggle: bool,
    },
}

/// One SDO client towards one server node; one transfer at a time.
#[derive(Debug, Clone)]
pub struct SdoClient {
    node: u8,
    index: u16,
    sub: u8,
    state: ClientState,
    deadline_ns: u64,
    timeout_ns: u64,
}

impl SdoClient {
    /// A client towards node `node`, each request timing out after `timeout_ns`.
    pub fn new(node: u8, timeout_ns: u64) -> SdoClient {
        SdoClient {
            node,
            index: 0,
            sub: 0,
            state: ClientState::Idle,
            deadline_ns: 0,
            timeout_ns,
        }
    }

    /// No transfer in progress.
    pub fn is_idle(&self) -> bool {
        self.state == ClientState::Idle
    }

    /// The server's node id.
    pub fn node(&self) -> u8 {
        self.node
    }

    /// When the transfer in progress times out.
    pub fn poll_timeout(&self) -> Option<u64> {
        (!self.is_idle()).then_some(self.deadline_ns)
    }

    fn request(&mut self, data: [u8; 8], now_ns: u64) -> Frame {
        self.deadline_ns = now_ns + self.timeout_ns;
        frame(SDO_RX_BASE + u32::from(self.node), data, now_ns)
    }

    /// Start writing `data` to `index:sub`: expedited up to 4 bytes,
    /// segmented beyond.
    pub fn download(&mut self, index: u16, sub: u8, data: &[u8], now_ns: u64) -> Frame {
        self.index = index;
        self.sub = sub;
        let mut d = mux(0x21, index, sub);
        let expedited = data.len() <= 4 && !data.is_empty();
        if expedited {
            d[0] = 0x23 | (((4 - data.len()) as u8) << 2);
            d[4..4 + data.len()].copy_from_slice(data);
        } else {
            d[4..8].copy_from_slice(&(data.len() as u32).to_le_bytes());
        }
        self.state = ClientState::DownloadInit {
            data: data.to_vec(),
            expedited,
        };
        self.request(d, now_ns)
    }

    /// Start reading `index:sub`.
    pub fn upload(&mut self, index: u16, sub: u8, now_ns: u64) -> Frame {
        self.index = index;
        self.sub = sub;
        self.state = ClientState::UploadInit;
        self.request(mux(0x40, index, sub), now_ns)
    }

    /// Time passes: a transfer past its deadline is aborted (the abort
    /// frame to send) and reported as timed out.
    pub fn handle_timeout(&mut self, now_ns: u64) -> Option<(Frame, SdoOutcome)> {
        if self.is_idle() || now_ns < self.deadline_ns {
            return None;
        }
        let f = self.abort_frame(0x0504_0000, now_ns);
        self.state = ClientState::Idle;
        Some((f, SdoOutcome::Timeout))
    }

    fn abort_frame(&self, code: u32, now_ns: u64) -> Frame {
        let mut d = mux(0x80, self.index, self.sub);
        d[4..8].copy_from_slice(&code.to_le_bytes());
        frame(SDO_RX_BASE + u32::from(self.node), d, now_ns)
    }

    /// A frame from the server (0x580 + node). Returns the next request to
    /// send, and the outcome when the transfer is over.
    pub fn handle_frame(&mut self, f: &Frame) -> (Option<Frame>, Option<SdoOutcome>) {
        if f.id != SDO_TX_BASE + u32::from(self.node) || self.is_idle() || f.is_rtr {
            return (None, None);
        }
        let now = f.timestamp_ns;
        let d = f.data;
        let scs = d[0] >> 5;
        if d[0] == 0x80 {
            self.state = ClientState::Idle;
            let code = u32::from_le_bytes([d[4], d[5], d[6], d[7]]);
            return (None, Some(SdoOutcome::Abort(code)));
        }
        let same_mux = u16::from_le_bytes([d[1], d[2]]) == self.index && d[3] == self.sub;
        let state = std::mem::replace(&mut self.state, ClientState::Idle);
        let fail = |this: &mut SdoClient, what: String| {
            let a = this.abort_frame(0x0504_0001, now);
            (Some(a), Some(SdoOutcome::Protocol(what)))
        };
        match state {
            ClientState::Idle => (None, None),
            ClientState::DownloadInit { data, expedited } => {
                if scs != 3 || !same_mux {
                    return fail(
                        self,
                        format!(
                            "expected an initiate-download answer, got command byte {:#04x}",
                            d[0]
                        ),
                    );
                }
                if expedited {
                    return (None, Some(SdoOutcome::Done(Vec::new())));
                }
                self.state = ClientState::DownloadSeg {
                    data,
                    pos: 0,
                    toggle: false,
                };
                (Some(self.next_segment(now)), None)
            }
            ClientState::DownloadSeg { data, pos, toggle } => {
                if scs != 1 || (d[0] >> 4) & 1 != u8::from(toggle) {
                    return fail(
                        self,
                        format!(
                            "expected a download-segment answer with toggle {}, got {:#04x}",
                            u8::from(toggle),
                            d[0]
                        ),
                    );
                }
                let sent = (data.len() - pos).min(7);
                if pos + sent >= data.len() {
                    return (None, Some(SdoOutcome::Done(Vec::new())));
                }
                self.state = ClientState::DownloadSeg {
                    data,
                    pos: pos + sent,
                    toggle: !toggle,
                };
                (Some(self.next_segment(now)), None)
            }
            ClientState::UploadInit => {
                if scs != 2 || !same_mux {
                    return fail(
                        self,
                        format!(
                            "expected an initiate-upload answer, got command byte {:#04x}",
                            d[0]
                        ),
                    );
                }
                let expedited = d[0] & 0x02 != 0;
                let sized = d[0] & 0x01 != 0;
                if expedited {
                    let n = if sized {
                        4 - ((d[0] >> 2) & 3) as usize
                    } else {
                        4
                    };
                    return (None, Some(SdoOutcome::Done(d[4..4 + n].to_vec())));
                }
                let size = sized.then(|| u32::from_le_bytes([d[4], d[5], d[6], d[7]]) as usize);
                self.state = ClientState::UploadSeg {
                    buf: Vec::with_capacity(size.unwrap_or(16)),
                    size,
                    toggle: false,
                };
                let r = self.request([0x60, 0, 0, 0, 0, 0, 0, 0], now);
                (Some(r), None)
            }
            ClientState::UploadSeg {
                mut buf,
                size,
                toggle,
            } => {
                if scs != 0 || (d[0] >> 4) & 1 != u8::from(toggle) {
                    return fail(
                        self,
                        format!(
                            "expected an upload segment with toggle {}, got {:#04x}",
                            u8::from(toggle),
                            d[0]
                        ),
                    );
                }
                let n = 7 - ((d[0] >> 1) & 7) as usize;
                buf.extend_from_slice(&d[1..1 + n]);
                if d[0] & 1 != 0 {
                    if let Some(s) = size
                        && s != buf.len()
                    {
                        return (
                            None,
                            Some(SdoOutcome::Protocol(format!(
                                "upload announced {s} bytes, sent {}",
                                buf.len()
                            ))),
                        );
                    }
                    return (None, Some(SdoOutcome::Done(buf)));
                }
                let t = !toggle;
                self.state = ClientState::UploadSeg {
                    buf,
                    size,
                    toggle: t,
                };
                let r = self.request([0x60 | (u8::from(t) << 4), 0, 0, 0, 0, 0, 0, 0], now);
                (Some(r), None)
            }
        }
    }

    fn next_segment(&mut self, now_ns: u64) -> Frame {
        let ClientState::DownloadSeg { data, pos, toggle } = &self.state else {
            unreachable!("only called in a segmented download");
        };
        let n = (data.len() - pos).min(7);
        let last = pos + n >= data.len();
        let mut d = [0u8; 8];
        d[0] = (u8::from(*toggle) << 4) | (((7 - n) as u8) << 1) | u8::from(last);
        d[1..1 + n].copy_from_slice(&data[*pos..pos + n]);
        self.request(d, now_ns)
    }
}

/// A server's transfer in progress.
#[derive(Debug, Clone, PartialEq)]
enum ServerState {
    Idle,
    Download {
        index: u16,
        sub: u8,
        buf: Vec<u8>,
        size: usize,
        toggle: bool,
    },
    Upload {
        data: Vec<u8>,
        pos: usize,
        toggle: bool,
    },
}

/// The SDO server of a (virtual) device over its object dictionary.
#[derive(Debug, Clone)]
pub struct SdoServer {
    node: u8,
    state: ServerState,
}

impl SdoServer {
    /// The server of node `node`.
    pub fn new(node: u8) -> SdoServer {
        SdoServer {
            node,
            state: ServerState::Idle,
        }
    }

    /// A request (0x600 + node): the answer to send, if any; a completed
    /// download is in `od` (its index and sub-index returned with the answer).
    pub fn handle_frame(
        &mut self,
        f: &Frame,
        od: &mut ObjectDictionary,
    ) -> Option<(Frame, Option<(u16, u8)>)> {
        if f.id != SDO_RX_BASE + u32::from(self.node) || f.dlc != 8 || f.is_rtr {
            return None;
        }
        let d = f.data;
        let now = f.timestamp_ns;
        let id = SDO_TX_BASE + u32::from(self.node);
        let index = u16::from_le_bytes([d[1], d[2]]);
        let sub = d[3];
        let abort = |index: u16, sub: u8, code: u32| {
            let mut a = mux(0x80, index, sub);
            a[4..8].copy_from_slice(&code.to_le_bytes());
            frame(id, a, now)
        };
        let ccs = d[0] >> 5;
        if d[0] == 0x80 {
            self.state = ServerState::Idle;
            return None;
        }
        let state = std::mem::replace(&mut self.state, ServerState::Idle);
        match (ccs, state) {
            (1, _) => {
                let expedited = d[0] & 0x02 != 0;
                if expedited {
                    let n = if d[0] & 1 != 0 {
                        4 - ((d[0] >> 2) & 3) as usize
                    } else {
                        4
                    };
                    match od.write(index, sub, &d[4..4 + n]) {
                        Ok(()) => Some((frame(id, mux(0x60, index, sub), now), Some((index, sub)))),
                        Err(code) => Some((abort(index, sub, code), None)),
                    }
                } else {
                    if let Err(code) = od.check_writable(index, sub) {
                        return Some((abort(index, sub, code), None));
                    }
                    let size = u32::from_le_bytes([d[4], d[5], d[6], d[7]]) as usize;
                    self.state = ServerState::Download {
                        index,
                        sub,
                        buf: Vec::new(),
                        size,
                        toggle: false,
                    };
                    Some((frame(id, mux(0x60, index, sub), now), None))
                }
            }
            (
                0,
                ServerState::Download {
                    index,
                    sub,
                    mut buf,
                    size,
                    toggle,
                },
            ) => {
                if (d[0] >> 4) & 1 != u8::from(toggle) {
                    return Some((abort(index, sub, 0x0503_0000), None));
                }
                let n = 7 - ((d[0] >> 1) & 7) as usize;
                buf.extend_from_slice(&d[1..1 + n]);
                let ack = frame(
                    id,
                    [0x20 | (u8::from(toggle) << 4), 0, 0, 0, 0, 0, 0, 0],
                    now,
                );
                if d[0] & 1 != 0 {
                    if buf.len() != size {
                        return Some((abort(index, sub, 0x0607_0010), None));
                    }
                    return match od.write(index, sub, &buf) {
                        Ok(()) => Some((ack, Some((index, sub)))),
                        Err(code) => Some((abort(index, sub, code), None)),
                    };
                }
                self.state = ServerState::Download {
                    index,
                    sub,
                    buf,
                    size,
                    toggle: !toggle,
                };
                Some((ack, None))
            }
            (2, _) => match od.read(index, sub) {
                Err(code) => Some((abort(index, sub, code), None)),
                Ok(data) if data.len() <= 4 && !data.is_empty() => {
                    let mut a = mux(0x43 | (((4 - data.len()) as u8) << 2), index, sub);
                    a[4..4 + data.len()].copy_from_slice(&data);
                    Some((frame(id, a, now), None))
                }
                Ok(data) => {
                    let mut a = mux(0x41, index, sub);
                    a[4..8].copy_from_slice(&(data.len() as u32).to_le_bytes());
                    self.state = ServerState::Upload {
                        data,
                        pos: 0,
                        toggle: false,
                    };
                    Some((frame(id, a, now), None))
                }
            },
            (3, ServerState::Upload { data, pos, toggle }) => {
                if (d[0] >> 4) & 1 != u8::from(toggle) {
                    return Some((abort(index, sub, 0x0503_0000), None));
                }
                let n = (data.len() - pos).min(7);
                let last = pos + n >= data.len();
                let mut a = [0u8; 8];
                a[0] = (u8::from(toggle) << 4) | (((7 - n) as u8) << 1) | u8::from(last);
                a[1..1 + n].copy_from_slice(&data[pos..pos + n]);
                if !last {
                    self.state = ServerState::Upload {
                        data,
                        pos: pos + n,
                        toggle: !toggle,
                    };
                }
                Some((frame(id, a, now), None))
            }
            _ => Some((abort(index, sub, 0x0504_0001), None)),
        }
    }
}
