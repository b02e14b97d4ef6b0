//! What a run leaves for its readers, apart from the supervisor that writes it: the metrics and their
//! percentiles, the counts, the status message, the recording's decoder, the `.hgrm` text, and the
//! report directory's safe reads and writes (`dir`, the one way into a run's directory, for the
//! supervisor that writes it and `stack-plot` that draws in it) with their error. The tools
//! (`stack-tools`), the benches and the tests read a run through this crate.

pub mod counts;
pub mod decode;
pub mod dir;
pub mod error;
pub mod hgrm;
pub mod hlog;
pub mod metric;
pub mod status;

pub use counts::Counts;
pub use decode::{DecodeError, Decoder};
pub use dir::ReportDir;
pub use error::ReportError;
pub use hgrm::percentile_distribution;
pub use metric::{Metric, Percentiles};
pub use status::{Limits, ProcessUsage, StatusMessage};
