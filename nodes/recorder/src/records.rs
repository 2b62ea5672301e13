//! MCAP records (spec: mcap.dev/spec, version 0): the encoders our writer needs and a bounds-checked
//! decoder. All integers little-endian; strings and byte arrays carry a u32 length, chunk records u64.

use std::collections::BTreeMap;
use std::io::Read;

pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

pub(crate) mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Opcode + u64 length in front of every record.
pub(crate) const RECORD_PREFIX: usize = 9;
/// A whole footer record: prefix + summary_start + summary_offset_start + summary_crc.
pub(crate) const FOOTER_LEN: usize = RECORD_PREFIX + 20;

// ---------------------------------------------------------------- encoding

pub(crate) fn put_u16(b: &mut Vec<u8>, v: u16) {
    b.extend_from_slice(&v.to_le_bytes());
}
pub(crate) fn put_u32(b: &mut Vec<u8>, v: u32) {
    b.extend_from_slice(&v.to_le_bytes());
}
pub(crate) fn put_u64(b: &mut Vec<u8>, v: u64) {
    b.extend_from_slice(&v.to_le_bytes());
}
pub(crate) fn put_str(b: &mut Vec<u8>, s: &str) {
    put_bytes32(b, s.as_bytes());
}
pub(crate) fn put_bytes32(b: &mut Vec<u8>, s: &[u8]) {
    put_u32(b, s.len() as u32);
    b.extend_from_slice(s);
}
pub(crate) fn put_str_map(b: &mut Vec<u8>, m: &BTreeMap<String, String>) {
    let len: usize = m.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
    put_u32(b, len as u32);
    for (k, v) in m {
        put_str(b, k);
        put_str(b, v);
    }
}

/// Appends one record: opcode, u64 content length (patched afterwards), content written by `f`.
pub(crate) fn record(b: &mut Vec<u8>, opcode: u8, f: impl FnOnce(&mut Vec<u8>)) {
    b.push(opcode);
    let at = b.len();
    b.extend_from_slice(&[0; 8]);
    f(b);
    let len = (b.len() - at - 8) as u64;
    b[at..at + 8].copy_from_slice(&len.to_le_bytes());
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct SchemaRec {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

impl SchemaRec {
    pub fn encode(&self, b: &mut Vec<u8>) {
        record(b, op::SCHEMA, |b| {
            put_u16(b, self.id);
            put_str(b, &self.name);
            put_str(b, &self.encoding);
            put_bytes32(b, &self.data);
        });
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ChannelRec {
    pub id: u16,
    pub schema_id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

impl ChannelRec {
    pub fn encode(&self, b: &mut Vec<u8>) {
        record(b, op::CHANNEL, |b| {
            put_u16(b, self.id);
            put_u16(b, self.schema_id);
            put_str(b, &self.topic);
            put_str(b, &self.message_encoding);
            put_str_map(b, &self.metadata);
        });
    }
}

/// Size of a message record without its payload.
pub(crate) const MESSAGE_OVERHEAD: usize = RECORD_PREFIX + 2 + 4 + 8 + 8;

/// Hot path: one message record, no closure, one reserve.
#[inline]
pub(crate) fn encode_message(b: &mut Vec<u8>, channel: u16, seq: u32, log: u64, publish: u64, data: &[u8]) {
    b.reserve(MESSAGE_OVERHEAD + data.len());
    b.push(op::MESSAGE);
    put_u64(b, (MESSAGE_OVERHEAD - RECORD_PREFIX + data.len()) as u64);
    put_u16(b, channel);
    put_u32(b, seq);
    put_u64(b, log);
    put_u64(b, publish);
    b.extend_from_slice(data);
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ChunkIndexRec {
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub chunk_start_offset: u64,
    pub chunk_length: u64,
    pub message_index_offsets: BTreeMap<u16, u64>,
    pub message_index_length: u64,
    pub compression: String,
    pub compressed_size: u64,
    pub uncompressed_size: u64,
}

impl ChunkIndexRec {
    pub fn encode(&self, b: &mut Vec<u8>) {
        record(b, op::CHUNK_INDEX, |b| {
            put_u64(b, self.message_start_time);
            put_u64(b, self.message_end_time);
            put_u64(b, self.chunk_start_offset);
            put_u64(b, self.chunk_length);
            put_u32(b, (self.message_index_offsets.len() * 10) as u32);
            for (&c, &o) in &self.message_index_offsets {
                put_u16(b, c);
                put_u64(b, o);
            }
            put_u64(b, self.message_index_length);
            put_str(b, &self.compression);
            put_u64(b, self.compressed_size);
            put_u64(b, self.uncompressed_size);
        });
    }

    fn decode(c: &mut Cur<'_>) -> Result<Self, String> {
        let message_start_time = c.u64("message_start_time")?;
        let message_end_time = c.u64("message_end_time")?;
        let chunk_start_offset = c.u64("chunk_start_offset")?;
        let chunk_length = c.u64("chunk_length")?;
        let mut offsets = c.sub32("message_index_offsets")?;
        let mut message_index_offsets = BTreeMap::new();
        while !offsets.is_empty() {
            let ch = offsets.u16("message_index_offsets channel")?;
            message_index_offsets.insert(ch, offsets.u64("message_index_offsets offset")?);
        }
        Ok(Self {
            message_start_time,
            message_end_time,
            chunk_start_offset,
            chunk_length,
            message_index_offsets,
            message_index_length: c.u64("message_index_length")?,
            compression: c.string("compression")?,
            compressed_size: c.u64("compressed_size")?,
            uncompressed_size: c.u64("uncompressed_size")?,
        })
    }
}

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct StatisticsRec {
    pub message_count: u64,
    pub schema_count: u16,
    pub channel_count: u32,
    pub attachment_count: u32,
    pub metadata_count: u32,
    pub chunk_count: u32,
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub channel_message_counts: BTreeMap<u16, u64>,
}

impl StatisticsRec {
    pub fn encode(&self, b: &mut Vec<u8>) {
        record(b, op::STATISTICS, |b| {
            put_u64(b, self.message_count);
            put_u16(b, self.schema_count);
            put_u32(b, self.channel_count);
            put_u32(b, self.attachment_count);
            put_u32(b, self.metadata_count);
            put_u32(b, self.chunk_count);
            put_u64(b, self.message_start_time);
            put_u64(b, self.message_end_time);
            put_u32(b, (self.channel_message_counts.len() * 10) as u32);
            for (&c, &n) in &self.channel_message_counts {
                put_u16(b, c);
                put_u64(b, n);
            }
        });
    }

    fn decode(c: &mut Cur<'_>) -> Result<Self, String> {
        let mut s = Self {
            message_count: c.u64("message_count")?,
            schema_count: c.u16("schema_count")?,
            channel_count: c.u32("channel_count")?,
            attachment_count: c.u32("attachment_count")?,
            metadata_count: c.u32("metadata_count")?,
            chunk_count: c.u32("chunk_count")?,
            message_start_time: c.u64("message_start_time")?,
            message_end_time: c.u64("message_end_time")?,
            channel_message_counts: BTreeMap::new(),
        };
        let mut m = c.sub32("channel_message_counts")?;
        while !m.is_empty() {
            let ch = m.u16("channel_message_counts channel")?;
            s.channel_message_counts.insert(ch, m.u64("channel_message_counts count")?);
        }
        Ok(s)
    }
}

pub(crate) fn encode_metadata(b: &mut Vec<u8>, name: &str, map: &BTreeMap<String, String>) {
    record(b, op::METADATA, |b| {
        put_str(b, name);
        put_str_map(b, map);
    });
}

// ---------------------------------------------------------------- decoding

/// Bounds-checked cursor; errors name the field that ran past the end.
#[derive(Debug)]
pub(crate) struct Cur<'a> {
    buf: &'a [u8],
}

impl<'a> Cur<'a> {
    pub fn new(buf: &'a [u8]) -> Self {
        Self { buf }
    }
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }
    pub fn remaining(&self) -> usize {
        self.buf.len()
    }
    pub fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        if self.buf.len() < n {
            return Err(format!("{what}: needs {n} bytes, record has {} left", self.buf.len()));
        }
        let (a, rest) = self.buf.split_at(n);
        self.buf = rest;
        Ok(a)
    }
    pub fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.buf)
    }
    pub fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.take(1, what)?[0])
    }
    pub fn u16(&mut self, what: &str) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2, what)?.try_into().unwrap()))
    }
    pub fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().unwrap()))
    }
    pub fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
    pub fn bytes32(&mut self, what: &str) -> Result<&'a [u8], String> {
        let n = self.u32(what)? as usize;
        self.take(n, what)
    }
    pub fn sub32(&mut self, what: &str) -> Result<Cur<'a>, String> {
        Ok(Cur::new(self.bytes32(what)?))
    }
    pub fn string(&mut self, what: &str) -> Result<String, String> {
        let b = self.bytes32(what)?;
        String::from_utf8(b.to_vec()).map_err(|_| format!("{what}: not UTF-8"))
    }
    pub fn str_map(&mut self, what: &str) -> Result<BTreeMap<String, String>, String> {
        let mut m = self.sub32(what)?;
        let mut out = BTreeMap::new();
        while !m.is_empty() {
            let k = m.string(what)?;
            out.insert(k, m.string(what)?);
        }
        Ok(out)
    }
    /// Next record: (opcode, content, offset of the record within this buffer's start).
    pub fn record(&mut self) -> Result<(u8, &'a [u8]), String> {
        let opcode = self.u8("record opcode")?;
        let len = self.u64("record length")?;
        if len > self.buf.len() as u64 {
            return Err(format!("record 0x{opcode:02x} claims {len} bytes, only {} left", self.buf.len()));
        }
        Ok((opcode, self.take(len as usize, "record content")?))
    }
}

pub(crate) fn decode_schema(content: &[u8]) -> Result<SchemaRec, String> {
    let mut c = Cur::new(content);
    Ok(SchemaRec {
        id: c.u16("schema id")?,
        name: c.string("schema name")?,
        encoding: c.string("schema encoding")?,
        data: c.bytes32("schema data")?.to_vec(),
    })
}

pub(crate) fn decode_channel(content: &[u8]) -> Result<ChannelRec, String> {
    let mut c = Cur::new(content);
    Ok(ChannelRec {
        id: c.u16("channel id")?,
        schema_id: c.u16("channel schema_id")?,
        topic: c.string("channel topic")?,
        message_encoding: c.string("channel message_encoding")?,
        metadata: c.str_map("channel metadata")?,
    })
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct MessageRef<'a> {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

pub(crate) fn decode_message(content: &[u8]) -> Result<MessageRef<'_>, String> {
    let mut c = Cur::new(content);
    Ok(MessageRef {
        channel_id: c.u16("message channel_id")?,
        sequence: c.u32("message sequence")?,
        log_time: c.u64("message log_time")?,
        publish_time: c.u64("message publish_time")?,
        data: c.rest(),
    })
}

#[derive(Debug)]
pub(crate) struct ChunkRef<'a> {
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: String,
    pub records: &'a [u8],
}

pub(crate) fn decode_chunk(content: &[u8]) -> Result<ChunkRef<'_>, String> {
    let mut c = Cur::new(content);
    let message_start_time = c.u64("chunk message_start_time")?;
    let message_end_time = c.u64("chunk message_end_time")?;
    let uncompressed_size = c.u64("chunk uncompressed_size")?;
    let uncompressed_crc = c.u32("chunk uncompressed_crc")?;
    let compression = c.string("chunk compression")?;
    let n = c.u64("chunk records length")?;
    let records = c.take(usize::try_from(n).unwrap_or(usize::MAX), "chunk records")?;
    Ok(ChunkRef { message_start_time, message_end_time, uncompressed_size, uncompressed_crc, compression, records })
}

impl ChunkRef<'_> {
    /// The chunk's records, decompressed and CRC-checked.
    pub fn decompress(&self) -> Result<Vec<u8>, String> {
        let size = self.uncompressed_size;
        let out = match self.compression.as_str() {
            "" => self.records.to_vec(),
            "lz4" => {
                // Cap the up-front allocation: a corrupt size field must not allocate gigabytes.
                let mut out = Vec::with_capacity(size.min(64 << 20) as usize);
                lz4_flex::frame::FrameDecoder::new(self.records)
                    .read_to_end(&mut out)
                    .map_err(|e| format!("lz4 chunk does not decompress: {e}"))?;
                out
            }
            other => {
                return Err(format!("chunk compression {other:?} is not supported (lz4 or none)"));
            }
        };
        if out.len() as u64 != size {
            return Err(format!("chunk decompresses to {} bytes, header says {size}", out.len()));
        }
        if self.uncompressed_crc != 0 {
            let crc = crc32fast::hash(&out);
            if crc != self.uncompressed_crc {
                return Err(format!("chunk CRC mismatch: computed {crc:08x}, stored {:08x}", self.uncompressed_crc));
            }
        }
        Ok(out)
    }
}

pub(crate) fn decode_chunk_index(content: &[u8]) -> Result<ChunkIndexRec, String> {
    ChunkIndexRec::decode(&mut Cur::new(content))
}

pub(crate) fn decode_statistics(content: &[u8]) -> Result<StatisticsRec, String> {
    StatisticsRec::decode(&mut Cur::new(content))
}

pub(crate) fn decode_metadata(content: &[u8]) -> Result<(String, BTreeMap<String, String>), String> {
    let mut c = Cur::new(content);
    let name = c.string("metadata name")?;
    Ok((name, c.str_map("metadata map")?))
}

/// Metadata index: (offset, length, name).
pub(crate) fn decode_metadata_index(content: &[u8]) -> Result<(u64, u64, String), String> {
    let mut c = Cur::new(content);
    Ok((c.u64("offset")?, c.u64("length")?, c.string("name")?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip() {
        let s = SchemaRec { id: 1, name: "a/msg/B".into(), encoding: "ros2msg".into(), data: b"int32 x".to_vec() };
        let mut b = Vec::new();
        s.encode(&mut b);
        let mut c = Cur::new(&b);
        let (o, content) = c.record().unwrap();
        assert_eq!(o, op::SCHEMA);
        assert_eq!(decode_schema(content).unwrap(), s);
        assert!(c.is_empty());

        let mut b = Vec::new();
        encode_message(&mut b, 7, 3, 10, 11, &[1, 2, 3]);
        let (o, content) = Cur::new(&b).record().unwrap();
        assert_eq!(o, op::MESSAGE);
        let m = decode_message(content).unwrap();
        assert_eq!((m.channel_id, m.sequence, m.log_time, m.publish_time, m.data), (7, 3, 10, 11, &[1u8, 2, 3][..]));
    }

    #[test]
    fn truncated_record_names_the_problem() {
        let mut b = Vec::new();
        encode_message(&mut b, 1, 1, 1, 1, &[0; 10]);
        b.truncate(b.len() - 1);
        let e = Cur::new(&b).record().unwrap_err();
        assert!(e.contains("claims"), "{e}");
    }
}
