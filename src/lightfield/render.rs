//! Light fields the tool renders itself.
