//! The command line, over the library: arguments ([`args`]), the runs
//! with their progress and summaries ([`run`], [`lightfield`] for the
//! light-field jobs), and the listings
//! ([`listing`]).

pub(crate) mod args;
pub(crate) mod lightfield;
pub(crate) mod listing;
pub(crate) mod run;

use indicatif::{MultiProgress, ProgressBar};
use std::sync::OnceLock;

/// Where every progress bar is drawn, shared with the logger so that log
/// lines print above the bars instead of breaking them.
pub(crate) fn bars() -> &'static MultiProgress {
    static BARS: OnceLock<MultiProgress> = OnceLock::new();
    BARS.get_or_init(MultiProgress::new)
}

/// `bar`, drawn through [`bars`].
pub(crate) fn shown(bar: ProgressBar) -> ProgressBar {
    bars().add(bar)
}
