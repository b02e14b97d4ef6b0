//! What the run writes to its report directory, below everything that writes there (the report, the
//! recording, the hlog files): the directory's safe writes and their error, which are
//! `report-format`'s (`stack-plot` draws in the same directory the same way).

pub use report_format::dir;
pub use report_format::error::ReportError;
