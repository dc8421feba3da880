//! Every picture neatwalk draws, in one place: the report's charts and network drawing,
//! the gait replays, and the small raster both bitmap formats draw on. It reads genomes
//! and episode records; it evaluates nothing and knows nothing of the service.
//!
//! | module | concept |
//! |---|---|
//! | [`plot`] | hand-written SVG charts that carry their data, PNG line charts, network drawings |
//! | [`replay`] | an episode drawn as an animated GIF |
//! | [`raster`] | the pixel buffer and 3x5 font that GIFs and PNG charts draw with |

pub mod plot;
pub mod raster;
pub mod replay;
