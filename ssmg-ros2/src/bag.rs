//! Reading rosbag2 MCAP files as a stream, in bounded memory, whatever a file holds.
//!
//! A reader of the MCAP format written for this crate from its specification: the
//! magic, then records (an opcode byte, a little-endian `u64` length, the content).
//! Schemas, channels and messages are read at the top level and inside chunks
//! (compressed with zstd or LZ4, or not); every other record is passed over by its
//! length. Nothing is read into memory before its length is checked against what is
//! left of the file and against [`BagLimits`]; a chunk is decompressed into one buffer
//! and its CRC checked before any of its messages is handed on, and a damaged chunk is
//! passed over and counted. A file that ends early (a recorder that lost power) gives
//! every message before the cut and says where it ends; a file that is not MCAP is an
//! error before anything else is read.
//!
//! [`bag_files`] finds a bag's files: a folder's `metadata.yaml` may name only
//! regular files inside the folder, each once.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::Ros2Error;

/// The first eight bytes of an MCAP file (and its last eight).
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// What a bag may ask of the reader's memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BagLimits {
    /// Largest message read; a larger one is passed over and counted.
    pub max_message_bytes: u64,
    /// Largest chunk decompressed (its uncompressed size); a larger one is passed over
    /// and counted.
    pub max_chunk_bytes: u64,
    /// Longest schema or channel record read.
    pub max_definition_bytes: u64,
}

impl Default for BagLimits {
    /// 256 MiB a message (a 4096 x 4096 `32FC1` image is 64 MiB), 256 MiB a chunk,
    /// 4 MiB a schema or channel.
    fn default() -> Self {
        Self {
            max_message_bytes: 256 << 20,
            max_chunk_bytes: 256 << 20,
            max_definition_bytes: 4 << 20,
        }
    }
}

/// One message handed on by [`read_messages`].
#[derive(Debug, Clone, Copy)]
pub struct BagMessage<'a> {
    /// Its channel's topic.
    pub topic: &'a str,
    /// Its channel's schema name (`sensor_msgs/msg/Image`), empty without a schema.
    pub schema: &'a str,
    /// Log time, nanoseconds.
    pub log_time_ns: u64,
    /// The serialised message.
    pub data: &'a [u8],
    /// Bytes of the file read so far (for progress).
    pub file_offset: u64,
}

/// What reading one file met besides its messages.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadReport {
    /// Messages handed on.
    pub messages: u64,
    /// Bytes of the file read.
    pub bytes: u64,
    /// Where and why the reading ended before the file's footer, if it did: the file
    /// ends early, or a record at the top level does not read as its kind.
    pub truncated: Option<String>,
    /// Chunks passed over: damaged (a CRC or a record that does not fit), compressed in
    /// an unknown way, or above [`BagLimits::max_chunk_bytes`]; each with why.
    pub damaged_chunks: Vec<String>,
    /// Messages passed over for their size ([`BagLimits::max_message_bytes`]).
    pub oversized_messages: u64,
}

#[derive(Debug, Clone)]
struct Channel {
    topic: String,
    schema: String,
}

/// The schemas and channels seen so far.
#[derive(Debug, Default)]
struct Definitions {
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, Channel>,
}

/// Most schemas or channels a file may define: a bag has tens.
const MAX_DEFINITIONS: usize = 65_536;

/// A cursor over a record's content, every read bounds-checked.
struct Cursor<'a> {
    bytes: &'a [u8],
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if n > self.bytes.len() {
            return Err(format!(
                "a field of {n} bytes in a record with {} left",
                self.bytes.len()
            ));
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }
    fn u16(&mut self) -> Result<u16, String> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64, String> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn string(&mut self) -> Result<&'a str, String> {
        let n = self.u32()? as usize;
        std::str::from_utf8(self.take(n)?).map_err(|_| "a string that is not UTF-8".to_owned())
    }
}

impl Definitions {
    /// Takes in a schema (opcode 3) or channel (opcode 4) record; a channel defined
    /// again is asked about again (`want`).
    fn define(
        &mut self,
        opcode: u8,
        content: &[u8],
        want: &mut HashMap<u16, bool>,
    ) -> Result<(), String> {
        if self.schemas.len() + self.channels.len() >= MAX_DEFINITIONS {
            return Err(format!("more than {MAX_DEFINITIONS} schemas and channels"));
        }
        let mut c = Cursor { bytes: content };
        let id = c.u16()?;
        if opcode == 3 {
            let name = c.string()?;
            self.schemas.insert(id, name.to_owned());
        } else {
            let schema_id = c.u16()?;
            let topic = c.string()?;
            let schema = self.schemas.get(&schema_id).cloned().unwrap_or_default();
            want.remove(&id);
            self.channels.insert(
                id,
                Channel {
                    topic: topic.to_owned(),
                    schema,
                },
            );
        }
        Ok(())
    }
}

/// Reads every message of one MCAP file in file order and hands each to `on_message`
/// (whose error stops the reading and is returned). `wanted(topic)` says which
/// channels' messages are read at all; the others are passed over unread.
pub fn read_messages(
    path: &Path,
    limits: &BagLimits,
    wanted: impl FnMut(&str) -> bool,
    on_message: impl FnMut(BagMessage<'_>) -> Result<(), Ros2Error>,
) -> Result<ReadReport, Ros2Error> {
    let bad = |why: String| Ros2Error::Bag {
        path: path.to_path_buf(),
        why,
    };
    let io = |source| Ros2Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(io)?;
    if !meta.is_file() {
        return Err(bad("not a regular file".into()));
    }
    let file = File::open(path).map_err(io)?;
    let mut reader = Reader {
        path,
        limits,
        stream: Stream {
            inner: BufReader::with_capacity(1 << 20, file),
            pos: 0,
            size: meta.len(),
        },
        defs: Definitions::default(),
        want: HashMap::new(),
        wanted,
        on_message,
        buf: Vec::new(),
        chunk: Vec::new(),
        report: ReadReport::default(),
    };
    let mut magic = [0u8; 8];
    if !reader.stream.fill(&mut magic).map_err(io)? || &magic != MAGIC {
        return Err(bad("not an MCAP file (no MCAP magic at its start)".into()));
    }
    reader.report.truncated = reader.records()?;
    reader.report.bytes = reader.stream.pos;
    Ok(reader.report)
}

/// The reading of one file.
struct Reader<'p, W, M> {
    path: &'p Path,
    limits: &'p BagLimits,
    stream: Stream,
    defs: Definitions,
    /// Per channel: whether its messages are read.
    want: HashMap<u16, bool>,
    wanted: W,
    on_message: M,
    buf: Vec<u8>,
    chunk: Vec<u8>,
    report: ReadReport,
}

impl<W, M> Reader<'_, W, M>
where
    W: FnMut(&str) -> bool,
    M: FnMut(BagMessage<'_>) -> Result<(), Ros2Error>,
{
    fn io(&self, start: u64) -> impl Fn(std::io::Error) -> Ros2Error + '_ {
        move |e| Ros2Error::Bag {
            path: self.path.to_path_buf(),
            why: format!("at byte {start}: {e}"),
        }
    }

    /// The records of the file up to its footer: `Some(why)` when a record that does
    /// not read as its kind, or the file's end, stops them first (what came before is
    /// kept).
    fn records(&mut self) -> Result<Option<String>, Ros2Error> {
        loop {
            let start = self.stream.pos;
            let mut head = [0u8; 9];
            if !self.stream.fill(&mut head).map_err(self.io(start))? {
                return Ok(Some(format!("ends at byte {start} without a footer")));
            }
            let opcode = head[0];
            let mut len = [0u8; 8];
            len.copy_from_slice(&head[1..]);
            let len = u64::from_le_bytes(len);
            let left = self.stream.size - self.stream.pos;
            if len > left {
                return Ok(Some(format!(
                    "the record at byte {start} claims {len} bytes, {left} are left"
                )));
            }
            let stop = match opcode {
                // Footer: the end.
                0x02 => {
                    self.stream.skip(len).map_err(self.io(start))?;
                    return Ok(None);
                }
                0x03 | 0x04 => self.definition(opcode, start, len)?,
                0x05 => self.message(start, len)?,
                0x06 => {
                    self.chunk(start, len)?;
                    None
                }
                // Header, indexes, attachments, statistics, metadata, data end, and
                // opcodes of later versions: passed over by their length.
                _ => {
                    self.stream.skip(len).map_err(self.io(start))?;
                    None
                }
            };
            if stop.is_some() {
                return Ok(stop);
            }
        }
    }

    fn definition(
        &mut self,
        opcode: u8,
        start: u64,
        len: u64,
    ) -> Result<Option<String>, Ros2Error> {
        if len > self.limits.max_definition_bytes {
            return Ok(Some(format!(
                "a schema or channel of {len} bytes at byte {start}, more than {}",
                self.limits.max_definition_bytes
            )));
        }
        read_into(&mut self.stream, &mut self.buf, len).map_err(self.io(start))?;
        Ok(self
            .defs
            .define(opcode, &self.buf, &mut self.want)
            .err()
            .map(|why| format!("the record at byte {start}: {why}")))
    }

    fn message(&mut self, start: u64, len: u64) -> Result<Option<String>, Ros2Error> {
        if len < 22 {
            return Ok(Some(format!(
                "a message record of {len} bytes at byte {start}"
            )));
        }
        let mut h = [0u8; 22];
        self.stream.fill(&mut h).map_err(self.io(start))?;
        let data_len = len - 22;
        let id = u16::from_le_bytes([h[0], h[1]]);
        let read = self.defs.channels.get(&id).is_some_and(|channel| {
            *self
                .want
                .entry(id)
                .or_insert_with(|| (self.wanted)(&channel.topic))
        });
        if read && data_len > self.limits.max_message_bytes {
            self.report.oversized_messages += 1;
        }
        if !read || data_len > self.limits.max_message_bytes {
            self.stream.skip(data_len).map_err(self.io(start))?;
            return Ok(None);
        }
        read_into(&mut self.stream, &mut self.buf, data_len).map_err(self.io(start))?;
        let mut t = [0u8; 8];
        t.copy_from_slice(&h[6..14]);
        self.report.messages += 1;
        let Some(channel) = self.defs.channels.get(&id) else {
            return Ok(None);
        };
        (self.on_message)(BagMessage {
            topic: &channel.topic,
            schema: &channel.schema,
            log_time_ns: u64::from_le_bytes(t),
            data: &self.buf,
            file_offset: self.stream.pos,
        })?;
        Ok(None)
    }

    fn chunk(&mut self, start: u64, len: u64) -> Result<(), Ros2Error> {
        let end = self.stream.pos + len;
        let outcome = match read_chunk(&mut self.stream, len, self.limits, &mut self.chunk) {
            Ok(()) => chunk_messages(
                &self.chunk,
                &mut self.defs,
                &mut self.want,
                &mut self.wanted,
                self.limits,
                &mut self.report,
                self.stream.pos,
                &mut self.on_message,
            )
            .map_err(|stop| match stop {
                ChunkStop::Damaged(why) => ChunkError::Damaged(why),
                ChunkStop::Caller(e) => ChunkError::Caller(e),
            }),
            Err(e) => Err(e),
        };
        match outcome {
            Ok(()) => Ok(()),
            Err(ChunkError::Io(e)) => Err(self.io(start)(e)),
            Err(ChunkError::Caller(e)) => Err(e),
            Err(ChunkError::Damaged(why)) => {
                self.report
                    .damaged_chunks
                    .push(format!("the chunk at byte {start}: {why}"));
                let rest = end.saturating_sub(self.stream.pos);
                self.stream.skip(rest).map_err(self.io(start))
            }
        }
    }
}

/// The file as read, with where it is.
struct Stream {
    inner: BufReader<File>,
    pos: u64,
    size: u64,
}

impl Stream {
    /// Fills `out` whole: `Ok(false)` at the end of the file (nothing or part read).
    fn fill(&mut self, out: &mut [u8]) -> std::io::Result<bool> {
        let mut got = 0;
        while got < out.len() {
            let n = self.inner.read(&mut out[got..])?;
            if n == 0 {
                self.pos += got as u64;
                return Ok(false);
            }
            got += n;
        }
        self.pos += got as u64;
        Ok(true)
    }

    fn skip(&mut self, n: u64) -> std::io::Result<()> {
        let n = n.min(self.size.saturating_sub(self.pos));
        let copied = std::io::copy(&mut (&mut self.inner).take(n), &mut std::io::sink())?;
        self.pos += copied;
        Ok(())
    }
}

/// Reads `n` bytes (already checked against the file's size and a limit) into `buf`.
fn read_into(r: &mut Stream, buf: &mut Vec<u8>, n: u64) -> std::io::Result<()> {
    buf.clear();
    let got = (&mut r.inner).take(n).read_to_end(buf)?;
    r.pos += got as u64;
    if (got as u64) < n {
        return Err(std::io::Error::new(
            std::io::ErrorKind::UnexpectedEof,
            "the file ends inside a record",
        ));
    }
    Ok(())
}

enum ChunkError {
    Io(std::io::Error),
    Damaged(String),
    Caller(Ros2Error),
}

/// Longest compression name read.
const MAX_COMPRESSION_NAME: u64 = 64;
/// The largest window a zstd frame may ask for: 2^27 bytes (128 MiB). zstd's levels
/// use at most 2^27; a frame asking for more is refused, not allocated.
const ZSTD_WINDOW_LOG_MAX: u32 = 27;

/// Decompresses the chunk whose content (`len` bytes) starts here into `out`, checking
/// its size and CRC.
fn read_chunk(
    r: &mut Stream,
    len: u64,
    limits: &BagLimits,
    out: &mut Vec<u8>,
) -> Result<(), ChunkError> {
    let damaged = |why: String| Err(ChunkError::Damaged(why));
    let mut h = [0u8; 32];
    if len < 36 || !r.fill(&mut h[..28]).map_err(ChunkError::Io)? {
        return damaged(format!("a chunk record of {len} bytes"));
    }
    let u64_at = |i: usize| {
        let mut a = [0u8; 8];
        a.copy_from_slice(&h[i..i + 8]);
        u64::from_le_bytes(a)
    };
    let uncompressed = u64_at(16);
    let crc = u32::from_le_bytes([h[24], h[25], h[26], h[27]]);
    let mut n = [0u8; 4];
    r.fill(&mut n).map_err(ChunkError::Io)?;
    let name_len = u64::from(u32::from_le_bytes(n));
    if name_len > MAX_COMPRESSION_NAME || 32 + name_len + 8 > len {
        return damaged(format!("a compression name of {name_len} bytes"));
    }
    let mut name = vec![0u8; name_len as usize];
    r.fill(&mut name).map_err(ChunkError::Io)?;
    let mut l = [0u8; 8];
    r.fill(&mut l).map_err(ChunkError::Io)?;
    let records_len = u64::from_le_bytes(l);
    if records_len != len - 32 - name_len - 8 {
        return damaged(format!(
            "records of {records_len} bytes in a chunk of {len}"
        ));
    }
    if uncompressed > limits.max_chunk_bytes {
        return damaged(format!(
            "{uncompressed} bytes uncompressed, more than the limit of {}",
            limits.max_chunk_bytes
        ));
    }
    out.clear();
    let mut body = (&mut r.inner).take(records_len);
    let read = match name.as_slice() {
        b"" => (&mut body).take(uncompressed + 1).read_to_end(out),
        b"zstd" => zstd::stream::read::Decoder::new(&mut body).and_then(|mut d| {
            d.window_log_max(ZSTD_WINDOW_LOG_MAX)?;
            d.take(uncompressed + 1).read_to_end(out)
        }),
        b"lz4" => {
            lz4::Decoder::new(&mut body).and_then(|d| d.take(uncompressed + 1).read_to_end(out))
        }
        _ => Ok(0),
    };
    // Whatever the decoder left of the records is read past, so that the stream stands
    // at the chunk's end.
    std::io::copy(&mut body, &mut std::io::sink()).map_err(ChunkError::Io)?;
    r.pos += records_len;
    if !matches!(name.as_slice(), b"" | b"zstd" | b"lz4") {
        return damaged(format!(
            "compressed with {:?}, which is not read (zstd, lz4 or none)",
            String::from_utf8_lossy(&name)
        ));
    }
    if let Err(e) = read {
        return damaged(format!("cannot decompress: {e}"));
    }
    if out.len() as u64 != uncompressed {
        return damaged(format!(
            "{} bytes decompressed, the chunk says {uncompressed}",
            out.len()
        ));
    }
    if crc != 0 && crc32fast::hash(out) != crc {
        return damaged("its CRC does not match its records".into());
    }
    Ok(())
}

enum ChunkStop {
    Damaged(String),
    Caller(Ros2Error),
}

/// Hands on the messages of a decompressed chunk. The chunk was checked whole, so a
/// record that does not fit is damage the CRC did not catch (a chunk without one).
#[allow(clippy::too_many_arguments)] // The reader's state, threaded through once.
fn chunk_messages(
    records: &[u8],
    defs: &mut Definitions,
    want: &mut HashMap<u16, bool>,
    wanted: &mut impl FnMut(&str) -> bool,
    limits: &BagLimits,
    report: &mut ReadReport,
    file_offset: u64,
    on_message: &mut impl FnMut(BagMessage<'_>) -> Result<(), Ros2Error>,
) -> Result<(), ChunkStop> {
    let mut c = Cursor { bytes: records };
    while !c.bytes.is_empty() {
        let opcode = c.take(1).map_err(ChunkStop::Damaged)?[0];
        let len = c.u64().map_err(ChunkStop::Damaged)?;
        let len = usize::try_from(len)
            .ok()
            .filter(|&n| n <= c.bytes.len())
            .ok_or_else(|| {
                ChunkStop::Damaged(format!(
                    "a record of {len} bytes with {} left",
                    c.bytes.len()
                ))
            })?;
        let content = c.take(len).map_err(ChunkStop::Damaged)?;
        match opcode {
            0x03 | 0x04 => defs
                .define(opcode, content, want)
                .map_err(ChunkStop::Damaged)?,
            0x05 => {
                let mut m = Cursor { bytes: content };
                let id = m.u16().map_err(ChunkStop::Damaged)?;
                let _sequence = m.u32().map_err(ChunkStop::Damaged)?;
                let log_time_ns = m.u64().map_err(ChunkStop::Damaged)?;
                let _publish = m.u64().map_err(ChunkStop::Damaged)?;
                let Some(channel) = defs.channels.get(&id) else {
                    continue;
                };
                if !*want.entry(id).or_insert_with(|| wanted(&channel.topic)) {
                    continue;
                }
                if m.bytes.len() as u64 > limits.max_message_bytes {
                    report.oversized_messages += 1;
                    continue;
                }
                report.messages += 1;
                on_message(BagMessage {
                    topic: &channel.topic,
                    schema: &channel.schema,
                    log_time_ns,
                    data: m.bytes,
                    file_offset,
                })
                .map_err(ChunkStop::Caller)?;
            }
            _ => {}
        }
    }
    Ok(())
}

/// Longest `metadata.yaml` read.
const MAX_METADATA_BYTES: u64 = 4 << 20;

/// The `.mcap` files of a bag: the file itself, or those a folder's `metadata.yaml`
/// lists (else every `.mcap` in the folder, in name order). A listed file must be a
/// regular file inside the folder (after following links), listed once.
pub fn bag_files(bag: &Path) -> Result<Vec<PathBuf>, Ros2Error> {
    #[derive(Deserialize)]
    struct Info {
        #[serde(default)]
        relative_file_paths: Vec<String>,
        #[serde(default)]
        storage_identifier: String,
    }
    #[derive(Deserialize)]
    struct Metadata {
        rosbag2_bagfile_information: Info,
    }

    let bad = |why: String| Ros2Error::Bag {
        path: bag.to_path_buf(),
        why,
    };
    let meta = std::fs::metadata(bag).map_err(|_| bad("no such file or folder".into()))?;
    if meta.is_file() {
        return Ok(vec![bag.to_path_buf()]);
    }
    if !meta.is_dir() {
        return Err(bad("neither a regular file nor a folder".into()));
    }
    let folder = bag.canonicalize().map_err(|e| bad(e.to_string()))?;
    let metadata = bag.join("metadata.yaml");
    if metadata.exists() {
        let text = ssmg_map::read_text_capped(&metadata, MAX_METADATA_BYTES)
            .map_err(|e| bad(e.to_string()))?;
        let m: Metadata =
            serde_saphyr::from_str(&text).map_err(|e| bad(format!("metadata.yaml: {e}")))?;
        let info = m.rosbag2_bagfile_information;
        if !info.storage_identifier.is_empty() && info.storage_identifier != "mcap" {
            return Err(bad(format!(
                "storage {:?}: only MCAP bags are read (ros2 bag convert makes one)",
                info.storage_identifier
            )));
        }
        let mut files: Vec<PathBuf> = Vec::new();
        for name in &info.relative_file_paths {
            let listed = bag.join(name);
            let real = listed
                .canonicalize()
                .map_err(|e| bad(format!("metadata.yaml lists {name:?}: {e}")))?;
            if !real.starts_with(&folder) {
                return Err(bad(format!(
                    "metadata.yaml lists {name:?}, which is outside the bag's folder"
                )));
            }
            if !std::fs::metadata(&real).is_ok_and(|m| m.is_file()) {
                return Err(bad(format!(
                    "metadata.yaml lists {name:?}, which is not a regular file"
                )));
            }
            if files.contains(&real) {
                return Err(bad(format!("metadata.yaml lists {name:?} twice")));
            }
            files.push(real);
        }
        if !files.is_empty() {
            return Ok(files);
        }
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(bag)
        .map_err(|e| bad(e.to_string()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.extension().is_some_and(|x| x == "mcap")
                && std::fs::symlink_metadata(p).is_ok_and(|m| m.is_file())
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(bad("no .mcap file in the folder".into()));
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(opcode: u8, content: &[u8]) -> Vec<u8> {
        let mut v = vec![opcode];
        v.extend((content.len() as u64).to_le_bytes());
        v.extend(content);
        v
    }

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend(s.as_bytes());
        v
    }

    fn schema(id: u16, name: &str) -> Vec<u8> {
        let mut c = id.to_le_bytes().to_vec();
        c.extend(string(name));
        c.extend(string("ros2msg"));
        c.extend(0u32.to_le_bytes());
        record(3, &c)
    }

    fn channel(id: u16, schema: u16, topic: &str) -> Vec<u8> {
        let mut c = id.to_le_bytes().to_vec();
        c.extend(schema.to_le_bytes());
        c.extend(string(topic));
        c.extend(string("cdr"));
        c.extend(0u32.to_le_bytes());
        record(4, &c)
    }

    fn message(channel: u16, t: u64, data: &[u8]) -> Vec<u8> {
        let mut c = channel.to_le_bytes().to_vec();
        c.extend(0u32.to_le_bytes());
        c.extend(t.to_le_bytes());
        c.extend(t.to_le_bytes());
        c.extend(data);
        record(5, &c)
    }

    fn chunk(records: &[u8], compression: &str, crc: bool) -> Vec<u8> {
        let body = match compression {
            "zstd" => zstd::stream::encode_all(records, 1).unwrap(),
            _ => records.to_vec(),
        };
        let mut c = 0u64.to_le_bytes().to_vec();
        c.extend(0u64.to_le_bytes());
        c.extend((records.len() as u64).to_le_bytes());
        c.extend(if crc { crc32fast::hash(records) } else { 0 }.to_le_bytes());
        c.extend(string(compression));
        c.extend((body.len() as u64).to_le_bytes());
        c.extend(body);
        record(6, &c)
    }

    fn file(records: &[Vec<u8>]) -> Vec<u8> {
        let mut v = MAGIC.to_vec();
        for r in records {
            v.extend(r);
        }
        v
    }

    /// A message read: topic, log time, data.
    type Got = (String, u64, Vec<u8>);

    fn read(bytes: &[u8]) -> Result<(Vec<Got>, ReadReport), Ros2Error> {
        // A name of its own per call: tests run in parallel and read the same bytes
        // (a name from the content let one remove the file another was reading).
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("ssmg-bag-{}-{n}.mcap", std::process::id()));
        std::fs::write(&path, bytes).unwrap();
        let mut got = Vec::new();
        let report = read_messages(
            &path,
            &BagLimits::default(),
            |_| true,
            |m| {
                got.push((m.topic.to_owned(), m.log_time_ns, m.data.to_vec()));
                Ok(())
            },
        );
        let _ = std::fs::remove_file(&path);
        report.map(|r| (got, r))
    }

    fn sample() -> Vec<Vec<u8>> {
        let inner = [
            channel(2, 1, "/b"),
            message(2, 7, b"in chunk"),
            message(1, 8, b"again"),
        ]
        .concat();
        vec![
            record(1, &[string("ros2"), string("test")].concat()),
            schema(1, "std_msgs/msg/String"),
            channel(1, 1, "/a"),
            message(1, 5, b"top level"),
            chunk(&inner, "zstd", true),
            chunk(&inner, "", false),
            record(0x0f, &[0; 4]),
            record(2, &[0; 20]),
        ]
    }

    #[test]
    fn messages_at_the_top_level_and_in_chunks_of_any_compression_are_read() {
        let (got, report) = read(&file(&sample())).unwrap();
        let topics: Vec<_> = got.iter().map(|g| (g.0.as_str(), g.1)).collect();
        assert_eq!(
            topics,
            [("/a", 5), ("/b", 7), ("/a", 8), ("/b", 7), ("/a", 8)]
        );
        assert_eq!(got[1].2, b"in chunk");
        assert_eq!(report.truncated, None);
        assert!(report.damaged_chunks.is_empty());
    }

    #[test]
    fn regression_a_record_longer_than_the_file_ends_the_reading_where_it_starts() {
        // A length of 2^64 - 9 panicked inside the mcap crate's reader.
        for len in [u64::MAX - 8, u64::MAX, 1 << 40] {
            let mut bytes = file(&sample()[..4]);
            let at = bytes.len();
            bytes.push(5);
            bytes.extend(len.to_le_bytes());
            bytes.extend([0; 30]);
            let (got, report) = read(&bytes).unwrap();
            assert_eq!(got.len(), 1);
            let why = report.truncated.unwrap();
            assert!(
                why.contains(&format!("the record at byte {at} claims")),
                "{why}"
            );
        }
    }

    #[test]
    fn a_file_cut_anywhere_gives_what_came_before_and_says_so() {
        let whole = file(&sample());
        for cut in 8..whole.len() - 1 {
            let (got, report) = read(&whole[..cut]).unwrap();
            assert!(got.len() <= 5);
            assert!(
                report.truncated.is_some() || report.messages == 5,
                "cut {cut}"
            );
        }
        assert!(
            read(&whole[..5])
                .unwrap_err()
                .to_string()
                .contains("no MCAP magic")
        );
        assert!(read(b"not mcap at all").is_err());
    }

    #[test]
    fn a_damaged_chunk_is_passed_over_and_counted() {
        let mut records = sample();
        let c = records[4].clone();
        // Flip one byte of the compressed records: the CRC or zstd catches it.
        let mut flipped = c.clone();
        let i = flipped.len() - 3;
        flipped[i] ^= 0x40;
        records[4] = flipped;
        let (got, report) = read(&file(&records)).unwrap();
        assert_eq!(got.len(), 3, "{report:?}");
        assert_eq!(report.damaged_chunks.len(), 1, "{report:?}");
        // A chunk whose uncompressed size is absurd is not allocated.
        let mut huge = c;
        huge[9 + 16..9 + 24].copy_from_slice(&u64::MAX.to_le_bytes());
        records[4] = huge;
        let (_, report) = read(&file(&records)).unwrap();
        assert!(
            report.damaged_chunks[0].contains("more than the limit"),
            "{report:?}"
        );
    }

    #[test]
    fn files_the_mcap_crate_writes_read_the_same_compressed_or_not() {
        use std::collections::BTreeMap;
        for compression in [
            Some(mcap::Compression::Zstd),
            Some(mcap::Compression::Lz4),
            None,
        ] {
            for chunked in [true, false] {
                let mut buf = std::io::Cursor::new(Vec::new());
                {
                    let mut w = mcap::WriteOptions::new()
                        .compression(compression)
                        .use_chunks(chunked)
                        .chunk_size(Some(200))
                        .create(&mut buf)
                        .unwrap();
                    let s = w
                        .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
                        .unwrap();
                    let c = w
                        .add_channel(s, "/chatter", "cdr", &BTreeMap::new())
                        .unwrap();
                    for i in 0..50u64 {
                        let header = mcap::records::MessageHeader {
                            channel_id: c,
                            sequence: i as u32,
                            log_time: i * 10,
                            publish_time: i * 10,
                        };
                        w.write_to_known_channel(&header, &vec![i as u8; 100 + i as usize])
                            .unwrap();
                    }
                    w.finish().unwrap();
                }
                let (got, report) = read(buf.get_ref()).unwrap();
                assert_eq!(
                    got.len(),
                    50,
                    "{compression:?} chunked {chunked}: {report:?}"
                );
                assert_eq!(report.truncated, None);
                for (i, (topic, t, data)) in got.iter().enumerate() {
                    assert_eq!((topic.as_str(), *t), ("/chatter", i as u64 * 10));
                    assert_eq!(data, &vec![i as u8; 100 + i]);
                }
            }
        }
    }

    #[test]
    fn a_string_longer_than_its_record_is_refused() {
        let mut c = 1u16.to_le_bytes().to_vec();
        c.extend(u32::MAX.to_le_bytes());
        let bytes = file(&[record(3, &c)]);
        let (got, report) = read(&bytes).unwrap();
        assert!(got.is_empty());
        let why = report.truncated.unwrap();
        assert!(why.contains("a field of 4294967295 bytes"), "{why}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 256, ..Default::default() })]

        #[test]
        fn any_damage_to_a_file_is_read_or_reported_never_a_panic(
            flips in proptest::collection::vec((0usize..2000, proptest::prelude::any::<u8>()), 0..6),
            cut in 8usize..2000,
        ) {
            let mut bytes = file(&sample());
            for (at, x) in flips {
                let i = 8 + at % (bytes.len() - 8);
                bytes[i] ^= x;
            }
            bytes.truncate(cut.min(bytes.len()));
            let (got, _) = read(&bytes).unwrap();
            proptest::prop_assert!(got.len() <= 64);
        }
    }

    #[test]
    fn what_is_not_a_regular_file_is_refused_before_it_is_read() {
        for p in ["/dev/zero", "/dev/null"] {
            let p = Path::new(p);
            if p.exists() {
                let e = read_messages(p, &BagLimits::default(), |_| true, |_| Ok(()))
                    .unwrap_err()
                    .to_string();
                assert!(e.contains("not a regular file"), "{e}");
            }
        }
    }
}
