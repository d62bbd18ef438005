//! The serialized FMU-state format: versioned, pointer-free, validated on load.
//!
//! ```text
//! offset  size  field
//! 0       8     magic "FMI2SST\0"
//! 8       4     format version (little endian u32) = FORMAT_VERSION
//! 12      4     GUID length g (u32)
//! 16      g     GUID (UTF-8)
//! 16+g    8     payload length p (u64)
//! 24+g    8     FNV-1a 64 checksum of the payload
//! 32+g    p     payload: postcard encoding of `SavedState`
//! ```
//! A state of another FMU (GUID), another format version, a truncated or corrupted byte
//! string is refused with a message that says which.

/// First bytes of every serialized state.
pub const MAGIC: [u8; 8] = *b"FMI2SST\0";
/// Format version written and the only one read.
pub const FORMAT_VERSION: u32 = 1;

/// FNV-1a, 64 bit.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Frame `payload` for `guid`.
pub fn frame(guid: &str, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(32 + guid.len() + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(guid.len() as u32).to_le_bytes());
    out.extend_from_slice(guid.as_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&fnv1a64(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// The payload of a framed state, after every check.
pub fn unframe<'a>(guid: &str, bytes: &'a [u8]) -> Result<&'a [u8], String> {
    let take = |at: usize, n: usize, what: &str| {
        bytes.get(at..at + n).ok_or_else(|| {
            format!(
                "serialized FMU state truncated: {} bytes, too short for the {what}",
                bytes.len()
            )
        })
    };
    if take(0, 8, "magic")? != MAGIC {
        return Err("not a serialized FMU state of this layer (bad magic bytes)".into());
    }
    let u32_at = |at: usize, what: &str| -> Result<u32, String> {
        Ok(u32::from_le_bytes(
            take(at, 4, what)?.try_into().expect("4 bytes"),
        ))
    };
    let u64_at = |at: usize, what: &str| -> Result<u64, String> {
        Ok(u64::from_le_bytes(
            take(at, 8, what)?.try_into().expect("8 bytes"),
        ))
    };
    let version = u32_at(8, "format version")?;
    if version != FORMAT_VERSION {
        return Err(format!(
            "serialized FMU state has format version {version}; this FMU reads version {FORMAT_VERSION}"
        ));
    }
    let g = u32_at(12, "GUID length")? as usize;
    if g > 1024 {
        return Err(format!("serialized FMU state corrupted (GUID length {g})"));
    }
    let got = take(16, g, "GUID")?;
    if got != guid.as_bytes() {
        return Err(format!(
            "serialized FMU state belongs to another FMU (GUID {}, this FMU is {guid})",
            String::from_utf8_lossy(got)
        ));
    }
    let p = u64_at(16 + g, "payload length")?;
    let sum = u64_at(24 + g, "checksum")?;
    let start = 32 + g;
    let avail = (bytes.len() - start.min(bytes.len())) as u64;
    if p != avail {
        return Err(format!(
            "serialized FMU state truncated or padded: payload of {p} bytes announced, {avail} present"
        ));
    }
    let payload = &bytes[start..];
    if fnv1a64(payload) != sum {
        return Err("serialized FMU state corrupted (checksum mismatch)".into());
    }
    Ok(payload)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_every_refusal() {
        let f = frame("g-1", b"hello");
        assert_eq!(unframe("g-1", &f).unwrap(), b"hello");
        assert!(unframe("g-2", &f).unwrap_err().contains("another FMU"));
        assert!(unframe("g-1", &f[..f.len() - 1])
            .unwrap_err()
            .contains("truncated"));
        assert!(unframe("g-1", &f[..10]).unwrap_err().contains("truncated"));
        let mut bad = f.clone();
        *bad.last_mut().unwrap() ^= 1;
        assert!(unframe("g-1", &bad).unwrap_err().contains("checksum"));
        let mut v = f.clone();
        v[8] = 9;
        assert!(unframe("g-1", &v).unwrap_err().contains("version 9"));
        assert!(unframe("g-1", b"garbage garbage garbage")
            .unwrap_err()
            .contains("magic"));
        assert!(unframe("g-1", &[]).unwrap_err().contains("truncated"));
    }
}
