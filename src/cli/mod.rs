//! The command line, over the library: arguments ([`args`]), the runs
//! with their progress and summaries ([`run`]), and the listings
//! ([`listing`]).

pub(crate) mod args;
pub(crate) mod listing;
pub(crate) mod run;
