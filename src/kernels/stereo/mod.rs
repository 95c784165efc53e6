//! Rectified binocular stereo: matching costs, aggregation (SGM), refinement.
