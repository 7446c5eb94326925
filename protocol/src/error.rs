//! Error enums of the protocol helpers.

/// A sample or a value destined for a sample is malformed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// The sample's `version` is not [`crate::PROTOCOL_VERSION`].
    #[error("{sample}: protocol version {got}, expected {expected}")]
    Version {
        /// Sample type name.
        sample: &'static str,
        /// Version found in the sample.
        got: u32,
        /// Version this build speaks.
        expected: u32,
    },
    /// A vector count (`n`, `n_coords`) exceeds the capacity of its array.
    #[error("{field}: count {got} exceeds the capacity {capacity}")]
    Count {
        /// Field holding the count.
        field: &'static str,
        /// Count found or requested.
        got: usize,
        /// Array capacity.
        capacity: usize,
    },
    /// Vectors passed together have different lengths.
    #[error("{field}: length {got}, expected {expected} (same as the first vector)")]
    Length {
        /// Offending argument.
        field: &'static str,
        /// Its length.
        got: usize,
        /// Length of the first vector.
        expected: usize,
    },
    /// A text does not fit its fixed buffer (only for texts that must not be truncated).
    #[error("{field}: {got} bytes do not fit the capacity of {capacity} bytes")]
    TooLong {
        /// Text field.
        field: &'static str,
        /// Text length, bytes.
        got: usize,
        /// Buffer capacity, bytes.
        capacity: usize,
    },
    /// A fixed text buffer does not hold valid UTF-8 in its first `len` bytes.
    #[error("{field}: not valid UTF-8")]
    Utf8 {
        /// Text field.
        field: &'static str,
    },
    /// An enum code (`kind`, `lifecycle`) is not one this version defines.
    #[error("{field}: unknown code {got}")]
    UnknownCode {
        /// Field holding the code.
        field: &'static str,
        /// Code found.
        got: u32,
    },
}

/// A service-name prefix is not acceptable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// The prefix is empty.
    #[error("service prefix is empty")]
    Empty,
    /// The prefix is longer than [`crate::MAX_PREFIX_LEN`] bytes.
    #[error("service prefix {prefix:?}: {len} bytes, at most {max} allowed")]
    TooLong {
        /// Prefix given.
        prefix: String,
        /// Its length, bytes.
        len: usize,
        /// Maximum length, bytes.
        max: usize,
    },
    /// The prefix holds a character outside `[A-Za-z0-9_.-/]`.
    #[error(
        "service prefix {prefix:?}: character {ch:?} at byte {at} not allowed (use A-Z a-z 0-9 _ - . /)"
    )]
    Character {
        /// Prefix given.
        prefix: String,
        /// Offending character.
        ch: char,
        /// Its byte offset.
        at: usize,
    },
    /// The prefix starts or ends with `/`, or holds an empty segment (`//`), `.` or `..`.
    #[error(
        "service prefix {prefix:?}: segments separated by '/' must be non-empty and not '.' or '..'"
    )]
    Segment {
        /// Prefix given.
        prefix: String,
    },
    /// iceoryx2 rejected the composed name.
    #[error("service name {name:?} rejected by iceoryx2: {reason}")]
    Iceoryx {
        /// Composed name.
        name: String,
        /// iceoryx2's error.
        reason: String,
    },
}
