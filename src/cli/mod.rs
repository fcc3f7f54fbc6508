//! The command line, over the library: arguments ([`args`]) and the runs
//! with their progress and summaries ([`run`]).

pub(crate) mod args;
pub(crate) mod run;
