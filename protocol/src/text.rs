//! Fixed-capacity UTF-8 text fields (`[u8; N]` plus a length).

use crate::ProtocolError;

/// Copies as much of `s` as fits into `dst`, cut at a character boundary, zero-fills the rest
/// and returns the number of bytes written.
pub(crate) fn write_truncated(dst: &mut [u8], s: &str) -> u32 {
    let mut end = s.len().min(dst.len());
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    dst[..end].copy_from_slice(&s.as_bytes()[..end]);
    dst[end..].fill(0);
    end as u32
}

/// Copies all of `s` into `dst` (zero-filling the rest) or fails without touching `dst`.
pub(crate) fn write_exact(
    dst: &mut [u8],
    s: &str,
    field: &'static str,
) -> Result<u32, ProtocolError> {
    if s.len() > dst.len() {
        return Err(ProtocolError::TooLong {
            field,
            got: s.len(),
            capacity: dst.len(),
        });
    }
    Ok(write_truncated(dst, s))
}

/// Reads the first `len` bytes of `buf` as UTF-8, checking `len` against the capacity.
pub(crate) fn read<'a>(
    buf: &'a [u8],
    len: u32,
    field: &'static str,
) -> Result<&'a str, ProtocolError> {
    let len = len as usize;
    let bytes = buf.get(..len).ok_or(ProtocolError::Count {
        field,
        got: len,
        capacity: buf.len(),
    })?;
    core::str::from_utf8(bytes).map_err(|_| ProtocolError::Utf8 { field })
}

/// Checks a sample's version field.
pub(crate) fn check_version(sample: &'static str, got: u32) -> Result<(), ProtocolError> {
    if got == crate::PROTOCOL_VERSION {
        Ok(())
    } else {
        Err(ProtocolError::Version {
            sample,
            got,
            expected: crate::PROTOCOL_VERSION,
        })
    }
}

/// Checks a vector count against its capacity and returns it as `usize`.
pub(crate) fn check_count(
    field: &'static str,
    n: u32,
    capacity: usize,
) -> Result<usize, ProtocolError> {
    let n = n as usize;
    if n <= capacity {
        Ok(n)
    } else {
        Err(ProtocolError::Count {
            field,
            got: n,
            capacity,
        })
    }
}

/// Copies equally long vectors into fixed arrays; all lengths must equal the first one and
/// fit `N`. Returns the common length. Nothing is written on error.
pub(crate) fn copy_vectors<const N: usize>(
    dst: &mut [&mut [f64; N]],
    src: &[(&'static str, &[f64])],
) -> Result<u32, ProtocolError> {
    let n = src.first().map_or(0, |(_, v)| v.len());
    for (field, v) in src {
        if v.len() != n {
            return Err(ProtocolError::Length {
                field,
                got: v.len(),
                expected: n,
            });
        }
    }
    if n > N {
        return Err(ProtocolError::Count {
            field: src.first().map_or("vector", |(f, _)| f),
            got: n,
            capacity: N,
        });
    }
    for (d, (_, s)) in dst.iter_mut().zip(src) {
        d[..n].copy_from_slice(s);
        d[n..].fill(0.0);
    }
    Ok(n as u32)
}

#[cfg(test)]
mod tests {
    #[test]
    fn truncation_stops_at_a_char_boundary() {
        let mut buf = [0xffu8; 5];
        // "aé€": a (1 byte), é (2 bytes), € (3 bytes): only "aé" fits in 5 bytes... plus 2 spare.
        let n = super::write_truncated(&mut buf, "aé€");
        assert_eq!(n, 3);
        assert_eq!(&buf, &[b'a', 0xc3, 0xa9, 0, 0]);
        assert_eq!(super::read(&buf, n, "t"), Ok("aé"));
    }

    #[test]
    fn read_rejects_bad_len_and_bad_utf8() {
        let buf = [0xffu8, 0, 0];
        assert!(super::read(&buf, 4, "t").is_err());
        assert!(super::read(&buf, 1, "t").is_err());
        assert_eq!(super::read(&buf, 0, "t"), Ok(""));
    }
}
