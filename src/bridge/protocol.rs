//! The bridge protocol's framing and typed blob access (version 1; the format
//! is defined in `python_bridge/PROTOCOL.md`).
//!
//! The decoder treats its input as hostile: every length is checked against
//! the limits below, and a claimed length is allocated at most
//! [`READ_STEP_BYTES`] ahead of the bytes that actually arrive. A blob in
//! one of the bridge's shared slots ([`SharedBlobs`]) is copied out as its
//! frame is read, so a decoded [`Message`] owns all its bytes.

use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::sync::OnceLock;

use serde_json::Value as Json;

pub const MAGIC: &[u8; 4] = b"USTB";
pub const VERSION: u32 = 1;
pub const MAX_HEADER_BYTES: u32 = 64 << 20;
pub const MAX_BLOBS: u32 = 1_000_000;
pub const MAX_BLOB_BYTES: u64 = 16 << 30;
/// Set in a blob's length when its bytes are in a shared slot: the slot's
/// index follows (u64) instead of the bytes.
pub const SHARED_BIT: u64 = 1 << 63;

/// One frame: a JSON header and its binary blobs.
#[derive(Clone, Debug, PartialEq)]
pub struct Message {
    pub header: Json,
    pub blobs: Vec<Vec<u8>>,
}

#[derive(Debug, thiserror::Error)]
pub enum ProtocolError {
    #[error("the bridge closed its output")]
    Closed,
    #[error("reading from the bridge failed: {0}")]
    Io(#[from] io::Error),
    #[error("bad frame: {0}")]
    Frame(String),
    /// The first bytes are not `USTB`: not a frame at all (often text
    /// printed on the protocol stream).
    #[error("bad frame: bad magic {0:?}")]
    BadMagic([u8; 4]),
    #[error("the bridge speaks protocol {0}, this tool speaks {VERSION}")]
    Version(u32),
    #[error("bad message: {0}")]
    Message(String),
}

fn bad(msg: impl Into<String>) -> ProtocolError {
    ProtocolError::Frame(msg.into())
}

fn pad8(n: usize) -> usize {
    (8 - n % 8) % 8
}

/// Writes `msg` as one frame.
pub fn write_message<W: Write>(w: &mut W, msg: &Message) -> io::Result<()> {
    let header = serde_json::to_vec(&msg.header)?;
    let mut head = Vec::with_capacity(16 + header.len() + 8);
    head.extend_from_slice(MAGIC);
    head.extend_from_slice(&VERSION.to_le_bytes());
    head.extend_from_slice(&(header.len() as u32).to_le_bytes());
    head.extend_from_slice(&(msg.blobs.len() as u32).to_le_bytes());
    head.extend_from_slice(&header);
    head.resize(head.len() + pad8(head.len()), 0);
    w.write_all(&head)?;
    for blob in &msg.blobs {
        w.write_all(&(blob.len() as u64).to_le_bytes())?;
        w.write_all(blob)?;
        w.write_all(&[0u8; 8][..pad8(blob.len())])?;
    }
    w.flush()
}

/// The most [`read_exact_vec`] allocates ahead of the bytes that arrived:
/// a blob up to this size (every blob the bridge sends in practice: its
/// messages are about 16 MiB) is one allocation of its exact size, read in
/// place; a larger claimed size grows by this much only as bytes arrive.
pub const READ_STEP_BYTES: u64 = 64 << 20;

/// Reads exactly `n` bytes into a vector of exactly that length, allocating
/// at most [`READ_STEP_BYTES`] beyond what has arrived.
fn read_exact_vec<R: Read>(r: &mut R, n: u64) -> Result<Vec<u8>, ProtocolError> {
    read_exact_in_steps(r, n, READ_STEP_BYTES)
}

/// [`read_exact_vec`] growing by `step` bytes at a time. Each step is
/// reserved exactly and read with `read_to_end`, which reads into the
/// reserved memory without zeroing it first (the pipe's reader fills it).
fn read_exact_in_steps<R: Read>(r: &mut R, n: u64, step: u64) -> Result<Vec<u8>, ProtocolError> {
    let mut out: Vec<u8> = Vec::new();
    while (out.len() as u64) < n {
        let step = (n - out.len() as u64).min(step);
        out.reserve_exact(step as usize);
        let got = r.by_ref().take(step).read_to_end(&mut out)?;
        if (got as u64) < step {
            return Err(bad(format!("truncated: expected {n} bytes, got {}", out.len())));
        }
    }
    Ok(out)
}

/// The bridge's shared slots (PROTOCOL.md, "Shared blobs"), opened from
/// the paths its `hello` offers: large blobs arrive in them instead of
/// through the pipe (an FX cache's frames: about half the CPU the pipe
/// costs). The memory is read with `pread`-like reads of the memfd, not
/// mapped: nothing of the tool ever refers to memory the bridge may be
/// writing, and the slots' pages count once, in the bridge.
#[derive(Debug)]
pub struct SharedBlobs {
    memory: File,
    /// Where a slot is given back: its index, one byte.
    freed: File,
    slots: u64,
    slot_bytes: u64,
}

impl SharedBlobs {
    /// Opens the slots `offer` (the `shared_blobs` field of `hello`) names.
    pub fn open(offer: &Json) -> io::Result<SharedBlobs> {
        let field = |k: &str| offer[k].as_str().ok_or_else(|| io::Error::new(io::ErrorKind::InvalidData, format!("shared_blobs has no {k}")));
        let number = |k: &str| offer[k].as_u64().ok_or_else(|| io::Error::new(io::ErrorKind::InvalidData, format!("shared_blobs has no {k}")));
        let slots = number("slots")?;
        if !(1..=255).contains(&slots) {
            return Err(io::Error::new(io::ErrorKind::InvalidData, format!("shared_blobs offers {slots} slots (1 to 255)")));
        }
        let memory = File::open(field("memory")?)?;
        let freed = std::fs::OpenOptions::new().write(true).open(field("freed")?)?;
        let slot_bytes = number("slot_bytes")?;
        if memory.metadata()?.len() < slots.saturating_mul(slot_bytes) {
            return Err(io::Error::new(io::ErrorKind::InvalidData, "shared_blobs: the memory is smaller than its slots"));
        }
        Ok(SharedBlobs { memory, freed, slots, slot_bytes })
    }

    /// Copies blob bytes `len` out of slot `slot` and gives the slot back.
    fn take(&self, slot: u64, len: u64) -> Result<Vec<u8>, ProtocolError> {
        if slot >= self.slots || len > self.slot_bytes {
            return Err(bad(format!("a shared blob of {len} bytes in slot {slot} (there are {} of {} bytes)", self.slots, self.slot_bytes)));
        }
        let mut memory = &self.memory;
        memory.seek(SeekFrom::Start(slot * self.slot_bytes))?;
        let out = read_exact_vec(&mut memory, len)?;
        // The bytes are the tool's now. A bridge that is gone no longer
        // needs its slot back (its end of the stream says what happened).
        let _ = (&self.freed).write_all(&[slot as u8]);
        Ok(out)
    }
}

fn read_u32<R: Read>(r: &mut R) -> Result<u32, ProtocolError> {
    let mut b = [0u8; 4];
    r.read_exact(&mut b).map_err(|e| if e.kind() == io::ErrorKind::UnexpectedEof { bad("truncated") } else { e.into() })?;
    Ok(u32::from_le_bytes(b))
}

/// Reads one frame. `Err(Closed)` on a clean end of stream before a frame.
pub fn read_message<R: Read>(r: &mut R) -> Result<Message, ProtocolError> {
    static NONE: OnceLock<SharedBlobs> = OnceLock::new();
    read_message_shared(r, &NONE)
}

/// [`read_message`] of a stream whose blobs may be in `shared` slots, looked
/// up when a shared blob is met (a shared blob with none set is a bad frame).
pub fn read_message_shared<R: Read>(r: &mut R, shared: &OnceLock<SharedBlobs>) -> Result<Message, ProtocolError> {
    let mut magic = [0u8; 4];
    let mut got = 0;
    while got < 4 {
        let n = r.read(&mut magic[got..])?;
        if n == 0 {
            return Err(if got == 0 { ProtocolError::Closed } else { bad("truncated magic") });
        }
        got += n;
    }
    if &magic != MAGIC {
        return Err(ProtocolError::BadMagic(magic));
    }
    let version = read_u32(r)?;
    if version != VERSION {
        return Err(ProtocolError::Version(version));
    }
    let header_len = read_u32(r)?;
    let blob_count = read_u32(r)?;
    if header_len > MAX_HEADER_BYTES {
        return Err(bad(format!("header of {header_len} bytes")));
    }
    if blob_count > MAX_BLOBS {
        return Err(bad(format!("{blob_count} blobs")));
    }
    let header_bytes = read_exact_vec(r, header_len as u64)?;
    read_exact_vec(r, pad8(16 + header_len as usize) as u64)?;
    let header: Json = serde_json::from_slice(&header_bytes).map_err(|e| bad(format!("header is not JSON: {e}")))?;
    if !header.is_object() || !header.get("type").is_some_and(Json::is_string) {
        return Err(bad("header is not an object with a string \"type\""));
    }
    let mut blobs = Vec::with_capacity(blob_count.min(1024) as usize);
    for _ in 0..blob_count {
        let mut b = [0u8; 8];
        r.read_exact(&mut b).map_err(|_| bad("truncated blob length"))?;
        let len = u64::from_le_bytes(b);
        if len & SHARED_BIT != 0 {
            r.read_exact(&mut b).map_err(|_| bad("truncated shared blob"))?;
            let shared = shared.get().ok_or_else(|| bad("a shared blob, but no shared slots were opened"))?;
            blobs.push(shared.take(u64::from_le_bytes(b), len & !SHARED_BIT)?);
            continue;
        }
        if len > MAX_BLOB_BYTES {
            return Err(bad(format!("blob of {len} bytes")));
        }
        let blob = read_exact_vec(r, len)?;
        read_exact_vec(r, pad8(len as usize) as u64)?;
        blobs.push(blob);
    }
    Ok(Message { header, blobs })
}

/// Decodes one frame from a byte slice (the fuzzing entry point).
pub fn decode(bytes: &[u8]) -> Result<Message, ProtocolError> {
    let mut cursor = bytes;
    read_message(&mut cursor)
}

impl Message {
    pub fn new(header: Json) -> Message {
        Message { header, blobs: vec![] }
    }

    pub fn kind(&self) -> &str {
        self.header["type"].as_str().unwrap_or("")
    }

    /// The field `key` of the header (`Json::Null` when absent).
    pub fn get(&self, key: &str) -> &Json {
        &self.header[key]
    }

    /// The blob a reference `{"blob", "dtype", "shape"}` points at, checked
    /// against its declared dtype and shape.
    fn blob_bytes<'a>(&'a self, r: &Json, dtype: &str) -> Result<(&'a [u8], Vec<usize>), ProtocolError> {
        let err = |m: String| ProtocolError::Message(m);
        let index = r["blob"].as_u64().ok_or_else(|| err(format!("not a blob reference: {r}")))? as usize;
        let got = r["dtype"].as_str().unwrap_or("");
        if got != dtype {
            return Err(err(format!("blob {index} has dtype {got}, expected {dtype}")));
        }
        let shape: Vec<usize> = r["shape"]
            .as_array()
            .ok_or_else(|| err(format!("blob {index} has no shape")))?
            .iter()
            .map(|d| d.as_u64().map(|d| d as usize))
            .collect::<Option<_>>()
            .ok_or_else(|| err(format!("blob {index} has a bad shape")))?;
        let bytes = self.blobs.get(index).ok_or_else(|| err(format!("blob {index} is missing")))?;
        let size = match dtype {
            "f64" => 8,
            "f32" | "i32" | "u32" => 4,
            _ => 1,
        };
        let count = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or_else(|| err("shape overflows".into()))?;
        if count.checked_mul(size) != Some(bytes.len()) {
            return Err(err(format!("blob {index} holds {} bytes, its shape {shape:?} needs {}", bytes.len(), count * size)));
        }
        Ok((bytes, shape))
    }

    /// The blob `r` points at as values of `T` (its dtype checked). Blobs are
    /// little-endian like the machine (checked at compile time below) and
    /// may be unaligned in the frame, so they are copied out.
    fn typed<T: bytemuck::Pod>(&self, r: &Json, dtype: &str) -> Result<(Vec<T>, Vec<usize>), ProtocolError> {
        let (bytes, shape) = self.blob_bytes(r, dtype)?;
        Ok((bytemuck::pod_collect_to_vec(bytes), shape))
    }

    /// [`Message::typed`] without the copy where it can: the blob's own
    /// bytes seen as `T`s when they are aligned for `T` (a blob is its own
    /// allocation, which the allocator aligns), else a copy.
    fn typed_slice<T: bytemuck::Pod>(&self, r: &Json, dtype: &str) -> Result<(std::borrow::Cow<'_, [T]>, Vec<usize>), ProtocolError> {
        let (bytes, shape) = self.blob_bytes(r, dtype)?;
        Ok(match bytemuck::try_cast_slice(bytes) {
            Ok(values) => (std::borrow::Cow::Borrowed(values), shape),
            Err(_) => (std::borrow::Cow::Owned(bytemuck::pod_collect_to_vec(bytes)), shape),
        })
    }

    /// The `f32` blob `r` points at, borrowed when aligned ([`Message::typed_slice`]):
    /// points, read once into their `Vec3`s.
    pub fn f32_slice(&self, r: &Json) -> Result<(std::borrow::Cow<'_, [f32]>, Vec<usize>), ProtocolError> {
        self.typed_slice(r, "f32")
    }

    /// The `i32` blob `r` points at, borrowed when aligned (topology).
    pub fn i32_slice(&self, r: &Json) -> Result<(std::borrow::Cow<'_, [i32]>, Vec<usize>), ProtocolError> {
        self.typed_slice(r, "i32")
    }

    pub fn f64s(&self, r: &Json) -> Result<(Vec<f64>, Vec<usize>), ProtocolError> {
        self.typed(r, "f64")
    }

    pub fn f32s(&self, r: &Json) -> Result<(Vec<f32>, Vec<usize>), ProtocolError> {
        self.typed(r, "f32")
    }

    pub fn i32s(&self, r: &Json) -> Result<(Vec<i32>, Vec<usize>), ProtocolError> {
        self.typed(r, "i32")
    }

    pub fn u32s(&self, r: &Json) -> Result<(Vec<u32>, Vec<usize>), ProtocolError> {
        self.typed(r, "u32")
    }

    pub fn u8s(&self, r: &Json) -> Result<(Vec<u8>, Vec<usize>), ProtocolError> {
        self.typed(r, "u8")
    }
}

// The protocol's blobs are little-endian; `typed` reinterprets them in the
// machine's order.
#[cfg(not(target_endian = "little"))]
compile_error!("the bridge protocol's blobs are little-endian; this tool reads them in native order");

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn round_trip_with_blobs() {
        let msg = Message {
            header: json!({"type": "x", "a": {"blob": 1, "dtype": "f32", "shape": [1, 3]}}),
            blobs: vec![vec![1, 2, 3], [1.0f32, 2.0, 3.0].iter().flat_map(|v| v.to_le_bytes()).collect()],
        };
        let mut buf = Vec::new();
        write_message(&mut buf, &msg).unwrap();
        assert_eq!(buf.len() % 8, 0);
        let back = decode(&buf).unwrap();
        assert_eq!(back, msg);
        assert_eq!(back.f32s(&back.header["a"]).unwrap(), (vec![1.0, 2.0, 3.0], vec![1, 3]));
        let (borrowed, shape) = back.f32_slice(&back.header["a"]).unwrap();
        assert_eq!((&*borrowed, shape), (&[1.0f32, 2.0, 3.0][..], vec![1, 3]));
        assert!(back.i32_slice(&back.header["a"]).is_err());
        assert!(back.f64s(&back.header["a"]).is_err());
    }

    #[test]
    fn blobs_are_read_whole_or_refused_in_steps() {
        let bytes: Vec<u8> = (0..10).collect();
        let got = read_exact_in_steps(&mut &bytes[..], 10, 3).unwrap();
        assert_eq!((got.len(), got.capacity()), (10, 10), "grown step by step to exactly its size");
        assert_eq!(got, bytes);
        assert_eq!(read_exact_in_steps(&mut &bytes[..], 10, 64).unwrap().capacity(), 10, "one allocation of its size");
        let short = read_exact_in_steps(&mut &bytes[..7], 10, 3).unwrap_err();
        assert_eq!(short.to_string(), "bad frame: truncated: expected 10 bytes, got 7");
    }

    /// A frame whose second blob is in slot 1 of two 8-byte slots: the
    /// blob is copied out of the memory and slot 1 is given back.
    #[test]
    fn a_shared_blob_is_copied_out_of_its_slot_and_the_slot_given_back() {
        let dir = tempfile::tempdir().unwrap();
        let (memory, freed) = (dir.path().join("memory"), dir.path().join("freed"));
        std::fs::write(&memory, b"AAAAAAAAslot-one").unwrap();
        std::fs::write(&freed, b"").unwrap();
        let offer = json!({"memory": memory, "freed": freed, "slots": 2, "slot_bytes": 8});
        let shared = OnceLock::new();
        shared.set(SharedBlobs::open(&offer).unwrap()).unwrap();
        let mut frame = Vec::new();
        write_message(&mut frame, &Message { header: json!({"type": "x"}), blobs: vec![vec![7, 7]] }).unwrap();
        frame[12..16].copy_from_slice(&2u32.to_le_bytes());
        let shared_ref = |slot: u64, len: u64| [(len | SHARED_BIT).to_le_bytes(), slot.to_le_bytes()].concat();
        let with = |slot, len| [&frame[..], &shared_ref(slot, len)].concat();
        let got = read_message_shared(&mut &with(1, 6)[..], &shared).unwrap();
        assert_eq!(got.blobs, vec![vec![7, 7], b"slot-o".to_vec()]);
        assert_eq!(std::fs::read(&freed).unwrap(), vec![1], "slot 1 is given back");
        // A slot that does not exist, a blob longer than a slot, a shared
        // blob on a stream without slots: bad frames, nothing given back.
        for (slot, len) in [(2, 4), (0, 9)] {
            let e = read_message_shared(&mut &with(slot, len)[..], &shared).unwrap_err();
            assert!(e.to_string().starts_with("bad frame: a shared blob of"), "{e}");
        }
        assert_eq!(decode(&with(0, 4)).unwrap_err().to_string(), "bad frame: a shared blob, but no shared slots were opened");
        assert_eq!(std::fs::read(&freed).unwrap(), vec![1]);
        // An offer whose memory is smaller than its slots is refused.
        let short = json!({"memory": memory, "freed": freed, "slots": 3, "slot_bytes": 8});
        assert!(SharedBlobs::open(&short).is_err());
    }

    #[test]
    fn hostile_frames_are_errors_not_allocations() {
        assert!(matches!(decode(b""), Err(ProtocolError::Closed)));
        assert!(decode(b"USTX\x01\0\0\0").is_err());
        let mut huge = b"USTB\x01\0\0\0".to_vec();
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        huge.extend_from_slice(&0u32.to_le_bytes());
        assert!(decode(&huge).is_err());
        // A claimed 1 GiB blob with 3 bytes behind it.
        let mut msg = Vec::new();
        write_message(&mut msg, &Message::new(json!({"type": "x"}))).unwrap();
        msg[12..16].copy_from_slice(&1u32.to_le_bytes());
        msg.extend_from_slice(&(1u64 << 30).to_le_bytes());
        msg.extend_from_slice(&[1, 2, 3]);
        assert!(decode(&msg).is_err());
        let mut v2 = Vec::new();
        write_message(&mut v2, &Message::new(json!({"type": "x"}))).unwrap();
        v2[4] = 2;
        assert!(matches!(decode(&v2), Err(ProtocolError::Version(2))));
    }
}
