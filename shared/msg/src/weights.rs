//! Policy weights from the learner to the simulators: a [`PolicyWeightsHeader`] as the iceoryx2
//! user header of a variable-length `[f32]` sample on `gdgr/<prefix>/weights`.

use iceoryx2::prelude::*;

use crate::check::Check;
use crate::error::ValidationError;

/// The largest policy a sample may carry (64 MiB of f32).
pub const MAX_POLICY_PARAMS: usize = 1 << 24;

/// The user header of a weights sample; the payload is `n_params` f32.
///
/// Layout (32 bytes, align 8): `version` 0, `n_params` 8, `checksum` 16, `layout_id` 24,
/// `reserved` 28..32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("gdgr.PolicyWeightsHeader.v1")]
pub struct PolicyWeightsHeader {
    /// Increases with every published policy; chunks carry the version that generated them.
    pub version: u64,
    /// Number of f32 in the payload.
    pub n_params: u64,
    /// [`fnv1a_f32`] of the payload.
    pub checksum: u64,
    /// Identifies the parameter order/architecture (the learner and simulators must agree).
    pub layout_id: u32,
    pub reserved: u32,
}

const CHECK: Check = Check("PolicyWeights");

impl PolicyWeightsHeader {
    /// The header for `weights`, after checking them (finite, at most [`MAX_POLICY_PARAMS`]).
    pub fn for_weights(
        version: u64,
        layout_id: u32,
        weights: &[f32],
    ) -> Result<Self, ValidationError> {
        CHECK.count(
            "n_params",
            weights.len() as u64,
            1,
            MAX_POLICY_PARAMS as u64,
        )?;
        CHECK.all_finite("weights", weights)?;
        Ok(Self {
            version,
            n_params: weights.len() as u64,
            checksum: fnv1a_f32(weights),
            layout_id,
            reserved: 0,
        })
    }

    /// Checks a received header against its payload: count, length, finiteness and checksum.
    pub fn validate_payload(&self, weights: &[f32]) -> Result<(), ValidationError> {
        CHECK.count("n_params", self.n_params, 1, MAX_POLICY_PARAMS as u64)?;
        CHECK.equal("n_params", self.n_params, weights.len() as u64)?;
        CHECK.equal("reserved", 0, self.reserved as u64)?;
        CHECK.all_finite("weights", weights)?;
        CHECK.equal("checksum", fnv1a_f32(weights), self.checksum)
    }
}

/// The payload checksum: [`gdgr_core::hash::fnv1a_f32`] (bit-exact over each value).
pub use gdgr_core::hash::fnv1a_f32;

/// An owned copy of a weights sample (header + payload), e.g. for comparing or storing.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyWeights {
    pub header: PolicyWeightsHeader,
    pub weights: Vec<f32>,
}

impl PolicyWeights {
    pub fn new(version: u64, layout_id: u32, weights: Vec<f32>) -> Result<Self, ValidationError> {
        let header = PolicyWeightsHeader::for_weights(version, layout_id, &weights)?;
        Ok(Self { header, weights })
    }

    pub fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate_payload(&self.weights)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_known_values() {
        assert_eq!(fnv1a_f32(&[]), 0xcbf2_9ce4_8422_2325);
        // FNV-1a of the four bytes 00 00 80 3f (1.0f32 little-endian), computed independently.
        let bytes = [0x00u8, 0x00, 0x80, 0x3f];
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in bytes {
            h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
        assert_eq!(fnv1a_f32(&[1.0]), h);
        assert_ne!(fnv1a_f32(&[0.0]), fnv1a_f32(&[-0.0]));
        assert_ne!(fnv1a_f32(&[1.0, 2.0]), fnv1a_f32(&[2.0, 1.0]));
    }

    #[test]
    fn header_validates_payload() {
        let w: Vec<f32> = (0..1000).map(|i| i as f32 * 0.001).collect();
        let p = PolicyWeights::new(3, 1, w.clone()).unwrap();
        p.validate().unwrap();

        let e = p.header.validate_payload(&w[..999]).unwrap_err();
        assert_eq!((e.message, e.field), ("PolicyWeights", "n_params"));
        let mut bad = w.clone();
        bad[10] += 1.0;
        assert_eq!(
            p.header.validate_payload(&bad).unwrap_err().field,
            "checksum"
        );
        bad[10] = f32::NAN;
        let e = p.header.validate_payload(&bad).unwrap_err();
        assert_eq!((e.field, e.index), ("weights", Some(10)));
        assert_eq!(
            PolicyWeightsHeader::for_weights(1, 1, &[])
                .unwrap_err()
                .field,
            "n_params"
        );
    }
}
