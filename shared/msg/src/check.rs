//! Small validation helpers shared by the message modules: each returns a [`ValidationError`]
//! naming the message and the field.

use crate::error::{Problem, ValidationError};

/// The validator of one message type.
#[derive(Clone, Copy)]
pub(crate) struct Check(pub(crate) &'static str);

impl Check {
    pub(crate) fn err(
        self,
        field: &'static str,
        index: Option<usize>,
        problem: Problem,
    ) -> ValidationError {
        ValidationError {
            message: self.0,
            field,
            index,
            problem,
        }
    }

    pub(crate) fn finite(self, field: &'static str, value: f32) -> Result<(), ValidationError> {
        if value.is_finite() {
            Ok(())
        } else {
            Err(self.err(field, None, Problem::NotFinite))
        }
    }

    /// Every element finite; the error names the first bad index.
    pub(crate) fn all_finite(
        self,
        field: &'static str,
        values: &[f32],
    ) -> Result<(), ValidationError> {
        match values.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(i) => Err(self.err(field, Some(i), Problem::NotFinite)),
        }
    }

    /// Finite and within `[min, max]`.
    pub(crate) fn range(
        self,
        field: &'static str,
        index: Option<usize>,
        value: f32,
        min: f32,
        max: f32,
    ) -> Result<(), ValidationError> {
        if !value.is_finite() {
            return Err(self.err(field, index, Problem::NotFinite));
        }
        if value < min || value > max {
            return Err(self.err(
                field,
                index,
                Problem::OutOfRange {
                    value: value as f64,
                    min: min as f64,
                    max: max as f64,
                },
            ));
        }
        Ok(())
    }

    /// A count within `[min, capacity]`.
    pub(crate) fn count(
        self,
        field: &'static str,
        value: u64,
        min: u64,
        capacity: u64,
    ) -> Result<(), ValidationError> {
        if value < min || value > capacity {
            Err(self.err(
                field,
                None,
                Problem::BadCount {
                    value,
                    min,
                    capacity,
                },
            ))
        } else {
            Ok(())
        }
    }

    /// A boolean stored as a byte: 0 or 1 only.
    pub(crate) fn flag(
        self,
        field: &'static str,
        index: Option<usize>,
        value: u8,
    ) -> Result<(), ValidationError> {
        if value <= 1 {
            Ok(())
        } else {
            Err(self.err(
                field,
                index,
                Problem::UnknownCode {
                    value: value as u64,
                },
            ))
        }
    }

    /// A bit set with only `known` bits allowed.
    pub(crate) fn bits(
        self,
        field: &'static str,
        value: u64,
        known: u64,
    ) -> Result<(), ValidationError> {
        if value & !known == 0 {
            Ok(())
        } else {
            Err(self.err(field, None, Problem::UnknownCode { value }))
        }
    }

    /// A code byte that must convert into the enum `T`.
    /// A refusal code: [`NO_REFUSAL_CODE`](crate::NO_REFUSAL_CODE) is `None`.
    pub(crate) fn refusal(
        self,
        value: u8,
    ) -> Result<Option<crate::RefusalReason>, ValidationError> {
        crate::RefusalReason::from_wire(value).map_err(|_| {
            self.err(
                "refusal",
                None,
                Problem::UnknownCode {
                    value: value as u64,
                },
            )
        })
    }

    pub(crate) fn code<T: TryFrom<u8>>(
        self,
        field: &'static str,
        value: u8,
    ) -> Result<T, ValidationError> {
        T::try_from(value).map_err(|_| {
            self.err(
                field,
                None,
                Problem::UnknownCode {
                    value: value as u64,
                },
            )
        })
    }

    pub(crate) fn equal(
        self,
        field: &'static str,
        expected: u64,
        found: u64,
    ) -> Result<(), ValidationError> {
        if expected == found {
            Ok(())
        } else {
            Err(self.err(field, None, Problem::Mismatch { expected, found }))
        }
    }

    pub(crate) fn zero_bytes(
        self,
        field: &'static str,
        bytes: &[u8],
    ) -> Result<(), ValidationError> {
        if bytes.iter().all(|&b| b == 0) {
            Ok(())
        } else {
            Err(self.err(field, None, Problem::NotZero))
        }
    }

    /// Array entries past the count must be all-zero bit patterns.
    pub(crate) fn zero_tail<T: Copy + Default + PartialEq>(
        self,
        field: &'static str,
        tail: &[T],
        offset: usize,
    ) -> Result<(), ValidationError> {
        match tail.iter().position(|v| *v != T::default()) {
            None => Ok(()),
            Some(i) => Err(self.err(field, Some(offset + i), Problem::NotZero)),
        }
    }
}
