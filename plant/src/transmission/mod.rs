//! The planetary gear train: topology, lever analysis, friction elements and shifting.
