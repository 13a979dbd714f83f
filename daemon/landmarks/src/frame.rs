//! JSON Lines wire type for landmark frames (CLI, recordings, test data).

use serde::{Deserialize, Serialize};

use crate::canonical::{
    CanonicalHand, CanonicalizeOptions, canonicalize, validate_orientations, validate_points,
};
use crate::error::LandmarkError;
use crate::format::{LandmarkFormat, Side};

/// One frame of landmarks, one JSON object per line.
///
/// ```json
/// {"t":0.033,"format":"mediapipe_world","side":"right","points":[[0.01,0.02,0.0], ...]}
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LandmarkFrame {
    /// Capture time, seconds.
    pub t: f64,
    /// Layout of `points`.
    pub format: LandmarkFormat,
    /// True anatomical side.
    pub side: Side,
    /// Positions, metres, in the format's order.
    pub points: Vec<[f64; 3]>,
    /// Joint orientations (x, y, z, w), same count and order as `points`;
    /// XR formats only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientations: Option<Vec<[f64; 4]>>,
}

impl LandmarkFrame {
    /// Parse and validate one JSON line.
    pub fn from_json_line(line: &str) -> Result<LandmarkFrame, LandmarkError> {
        let frame: LandmarkFrame = serde_json::from_str(line)?;
        frame.validate()?;
        Ok(frame)
    }

    /// Serialise as one JSON line (no trailing newline).
    pub fn to_json_line(&self) -> String {
        // Plain data of f64s and enums: serialisation cannot fail.
        serde_json::to_string(self).expect("LandmarkFrame serialises")
    }

    /// Check time, point count, finiteness and orientations.
    pub fn validate(&self) -> Result<(), LandmarkError> {
        if !self.t.is_finite() {
            return Err(LandmarkError::NonFiniteTime(self.t));
        }
        validate_points(self.format, &self.points)?;
        validate_orientations(self.format, self.orientations.as_deref())
    }

    /// Canonicalise this frame (see [`canonicalize`]).
    pub fn canonicalize(&self, opts: &CanonicalizeOptions) -> Result<CanonicalHand, LandmarkError> {
        canonicalize(
            self.format,
            self.side,
            &self.points,
            self.orientations.as_deref(),
            opts,
        )
    }

    /// Copy with every value rounded to `decimals` places (compact files).
    pub fn rounded(&self, decimals: i32) -> LandmarkFrame {
        let scale = 10f64.powi(decimals);
        let round = |v: f64| (v * scale).round() / scale;
        LandmarkFrame {
            t: round(self.t),
            format: self.format,
            side: self.side,
            points: self.points.iter().map(|p| p.map(round)).collect(),
            orientations: self
                .orientations
                .as_ref()
                .map(|o| o.iter().map(|q| q.map(round)).collect()),
        }
    }
}
