//! What a run leaves for its readers, apart from the supervisor that writes it: the metrics and their
//! percentiles, the counts, the status message, the recording's decoder and the `.hgrm` text. The
//! tools (`stack-tools`), the benches and the tests read a run through this crate.

pub mod counts;
pub mod decode;
pub mod hgrm;
pub mod metric;
pub mod status;

pub use counts::Counts;
pub use decode::{DecodeError, Decoder};
pub use hgrm::percentile_distribution;
pub use metric::{Metric, Percentiles};
pub use status::{Limits, StatusMessage};
