//! The envelope every payload crosses zenoh in: the bytes of one gdgr message as they are, after
//! a small header naming their type.
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `GDGW` |
//! | 4 | 1 | envelope version ([`ENVELOPE_VERSION`]) |
//! | 5 | 1 | type name length `n` (1..=255) |
//! | 6 | 2 | reserved, zero |
//! | 8 | n | the iceoryx2 type name, ASCII (`gdgr.FeedObservation.v2`: carries the layout version) |
//! | 8 + n | rest | the message's bytes |
//!
//! [`open`] checks all of it against the type the receiving side expects, so a peer built with
//! another layout (another type version) is refused by name before its bytes are looked at; the
//! size and the value are then checked where the bytes become a message
//! (`gdgr_msg::carry::from_bytes`).

/// The first four bytes of every envelope.
pub const MAGIC: [u8; 4] = *b"GDGW";
/// The version of this layout; a peer with another is refused.
pub const ENVELOPE_VERSION: u8 = 1;
const HEADER: usize = 8;

/// Why the bytes that arrived are not an envelope of the expected type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EnvelopeError {
    #[error("not a gdgr gateway envelope ({len} bytes, no GDGW header)")]
    NotEnvelope { len: usize },
    #[error("envelope version {got}, this gateway speaks version {ENVELOPE_VERSION}")]
    Version { got: u8 },
    #[error(
        "type {got:?} arrived where {expected:?} is carried (the peer runs another message layout)"
    )]
    Type { expected: String, got: String },
}

/// Writes the envelope of `payload` of type `type_name` into `out` (cleared first).
pub fn seal(type_name: &str, payload: &[u8], out: &mut Vec<u8>) {
    let name = type_name.as_bytes();
    debug_assert!(!name.is_empty() && name.len() <= 255);
    out.clear();
    out.reserve(HEADER + name.len() + payload.len());
    out.extend_from_slice(&MAGIC);
    out.push(ENVELOPE_VERSION);
    out.push(name.len() as u8);
    out.extend_from_slice(&[0, 0]);
    out.extend_from_slice(name);
    out.extend_from_slice(payload);
}

/// The payload of an envelope whose type is `expected`.
pub fn open<'a>(bytes: &'a [u8], expected: &str) -> Result<&'a [u8], EnvelopeError> {
    if bytes.len() < HEADER || bytes[..4] != MAGIC || bytes[6..8] != [0, 0] {
        return Err(EnvelopeError::NotEnvelope { len: bytes.len() });
    }
    if bytes[4] != ENVELOPE_VERSION {
        return Err(EnvelopeError::Version { got: bytes[4] });
    }
    let n = bytes[5] as usize;
    let Some(name) = bytes.get(HEADER..HEADER + n).filter(|_| n > 0) else {
        return Err(EnvelopeError::NotEnvelope { len: bytes.len() });
    };
    if name != expected.as_bytes() {
        return Err(EnvelopeError::Type {
            expected: expected.to_string(),
            got: String::from_utf8_lossy(name).into_owned(),
        });
    }
    Ok(&bytes[HEADER + n..])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sealed_bytes_open_as_they_were() {
        let mut e = Vec::new();
        seal("gdgr.FeedObservation.v2", &[1, 2, 3], &mut e);
        assert_eq!(&e[..4], b"GDGW");
        assert_eq!(open(&e, "gdgr.FeedObservation.v2").unwrap(), &[1, 2, 3]);
        assert_eq!(
            open(&e, "gdgr.FeedObservation.v3"),
            Err(EnvelopeError::Type {
                expected: "gdgr.FeedObservation.v3".into(),
                got: "gdgr.FeedObservation.v2".into()
            })
        );
        let mut v = e.clone();
        v[4] = 9;
        assert_eq!(
            open(&v, "gdgr.FeedObservation.v2"),
            Err(EnvelopeError::Version { got: 9 })
        );
        assert!(matches!(
            open(&e[..10], "gdgr.FeedObservation.v2"),
            Err(EnvelopeError::NotEnvelope { .. })
        ));
        assert!(matches!(
            open(b"hello world", "x"),
            Err(EnvelopeError::NotEnvelope { .. })
        ));
        assert!(matches!(
            open(&[], "x"),
            Err(EnvelopeError::NotEnvelope { .. })
        ));
    }
}
