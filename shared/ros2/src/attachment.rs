//! rmw_zenoh's per-message attachment.
//!
//! Contract: every sample rmw_zenoh publishes carries a 33-byte attachment,
//! written by zenoh-ext's serializer: the sequence number (i64 LE, from 1
//! per publisher), the source timestamp (i64 LE, ns since the Unix epoch)
//! and the 16-byte publisher GID as a sequence (LEB128 length `0x10`, then
//! the bytes). rmw_zenoh drops samples without one, so every sample rigcal
//! publishes has it.
//!
//! Key design decision: the layout is fixed, so it is written and checked by
//! hand here (no serializer state to keep in step), and a malformed
//! attachment is an error naming what is wrong, never a panic.

/// The fields of one attachment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Per-publisher sequence number, from 1.
    pub sequence_number: i64,
    /// When the sample was published, ns since the Unix epoch.
    pub source_timestamp: i64,
    /// The publisher's GID.
    pub source_gid: [u8; 16],
}

/// The attachment's size in bytes.
pub const ATTACHMENT_LEN: usize = 33;

/// An attachment that is not rmw_zenoh's layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("rmw_zenoh attachment of {len} bytes is malformed: {what}")]
pub struct AttachmentError {
    /// Its length.
    pub len: usize,
    /// What is wrong.
    pub what: &'static str,
}

impl Attachment {
    /// The 33 bytes.
    pub fn to_bytes(&self) -> [u8; ATTACHMENT_LEN] {
        let mut b = [0u8; ATTACHMENT_LEN];
        b[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp.to_le_bytes());
        b[16] = 16;
        b[17..].copy_from_slice(&self.source_gid);
        b
    }

    /// Parses the 33 bytes.
    pub fn parse(b: &[u8]) -> Result<Self, AttachmentError> {
        let err = |what| AttachmentError { len: b.len(), what };
        if b.len() != ATTACHMENT_LEN {
            return Err(err(
                "expected 33 bytes (i64 sequence, i64 timestamp, 16-byte GID)",
            ));
        }
        if b[16] != 16 {
            return Err(err("the GID length byte is not 16"));
        }
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&b[17..]);
        Ok(Self {
            sequence_number: i64::from_le_bytes(b[..8].try_into().expect("8 bytes")),
            source_timestamp: i64::from_le_bytes(b[8..16].try_into().expect("8 bytes")),
            source_gid: gid,
        })
    }
}

/// A GID for one of our endpoints: 16 bytes derived from its liveliness
/// token (FNV-1a over the token, twice with different offsets). rmw_zenoh
/// uses an XXH3-128 of the token; any value unique per endpoint serves,
/// since a GID only has to tell publishers apart.
pub fn gid_of(token: &str) -> [u8; 16] {
    let fnv = |seed: u64| {
        token.bytes().fold(seed, |h, b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
    };
    let mut g = [0u8; 16];
    g[..8].copy_from_slice(&fnv(0xcbf2_9ce4_8422_2325).to_le_bytes());
    g[8..].copy_from_slice(&fnv(0x6c62_272e_07bb_0142).to_le_bytes());
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_matches_the_layout() {
        let a = Attachment {
            sequence_number: 1,
            source_timestamp: 0x0102_0304_0506_0708,
            source_gid: [0xaa; 16],
        };
        let b = a.to_bytes();
        assert_eq!(&b[..8], &[1, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(&b[8..16], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(b[16], 0x10);
        assert_eq!(Attachment::parse(&b).unwrap(), a);
        assert!(Attachment::parse(&b[..32]).is_err());
        let mut bad = b;
        bad[16] = 15;
        assert!(Attachment::parse(&bad)
            .unwrap_err()
            .to_string()
            .contains("GID length"));
    }
}
