//! The views of a light field on disk: layouts, order, sizes.
