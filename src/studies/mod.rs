//! Whole studies run by one command beside the report: the cost and accuracy bench, and the table of
//! numerical extremes.

pub mod bench;
pub mod stability;
