//! Whether a model's size is plausible for a piece of furniture or a household object, and the
//! unit it was most likely written in where it is not. A library that gives no `size_m` leaves the
//! model's own units in charge, and exporters disagree on them: a chair 90 units tall was modelled
//! in centimetres, one 900 units tall in millimetres. The catalog must be in metres, or every fit
//! against it stretches its assets far from their real size.

/// What ingestion makes of a model's size where the metadata gives none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SizeReading {
    /// Plausible as it stands, in metres.
    Metres,
    /// Implausible in metres, plausible in `unit`: the model is scaled by `unit.factor()`.
    Unit(ModelUnit),
    /// Implausible in every unit tried; left as it is.
    Implausible,
}

/// Units models are commonly written in, besides metres.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelUnit {
    Millimetres,
    Centimetres,
    Decimetres,
    Inches,
    /// A model written a hundred times too small (a centimetre model exported with metres'
    /// scale applied twice).
    Hectometres,
}

impl ModelUnit {
    /// Metres per model unit.
    pub fn factor(self) -> f32 {
        match self {
            ModelUnit::Millimetres => 0.001,
            ModelUnit::Centimetres => 0.01,
            ModelUnit::Decimetres => 0.1,
            ModelUnit::Inches => 0.0254,
            ModelUnit::Hectometres => 100.0,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            ModelUnit::Millimetres => "millimetres",
            ModelUnit::Centimetres => "centimetres",
            ModelUnit::Decimetres => "decimetres",
            ModelUnit::Inches => "inches",
            ModelUnit::Hectometres => "hectometres",
        }
    }
}

/// The longest side an indoor object has, metres: a rug or a kitchen run is a few metres long,
/// nothing in a room is longer than the room.
pub const LONGEST_PLAUSIBLE: f32 = 8.0;
/// The longest side of the smallest object a room holds (a remote control, a cup is 0.1 m).
pub const SHORTEST_PLAUSIBLE: f32 = 0.03;

/// Units tried, in order, for a model too large (metric first: where centimetres and inches both
/// give a plausible size, centimetres are far more common in exported furniture).
const SMALLER: [ModelUnit; 4] = [
    ModelUnit::Centimetres,
    ModelUnit::Millimetres,
    ModelUnit::Inches,
    ModelUnit::Decimetres,
];
const LARGER: [ModelUnit; 1] = [ModelUnit::Hectometres];

fn plausible(longest: f32) -> bool {
    (SHORTEST_PLAUSIBLE..=LONGEST_PLAUSIBLE).contains(&longest)
}

/// How to read a model whose longest side is `longest` model units.
pub fn read_size(longest: f32) -> SizeReading {
    if !longest.is_finite() || longest <= 0.0 {
        return SizeReading::Implausible;
    }
    if plausible(longest) {
        return SizeReading::Metres;
    }
    let tried: &[ModelUnit] = if longest > LONGEST_PLAUSIBLE { &SMALLER } else { &LARGER };
    tried
        .iter()
        .find(|u| plausible(longest * u.factor()))
        .map_or(SizeReading::Implausible, |&u| SizeReading::Unit(u))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metres_stay_and_other_units_are_recognised() {
        assert_eq!(read_size(0.9), SizeReading::Metres);
        assert_eq!(read_size(0.03), SizeReading::Metres);
        assert_eq!(read_size(8.0), SizeReading::Metres);
        // A chair 90 cm tall; a wardrobe 2,100 mm tall (in centimetres 21 m, too long).
        assert_eq!(read_size(90.0), SizeReading::Unit(ModelUnit::Centimetres));
        assert_eq!(read_size(2100.0), SizeReading::Unit(ModelUnit::Millimetres));
        // 800 units is 8 m in centimetres: still plausible, and metric wins over inches.
        assert_eq!(read_size(800.0), SizeReading::Unit(ModelUnit::Centimetres));
        // A cup exported a hundred times too small.
        assert_eq!(read_size(0.001), SizeReading::Unit(ModelUnit::Hectometres));
    }

    #[test]
    fn nothing_fits_a_size_no_unit_explains() {
        assert_eq!(read_size(1e9), SizeReading::Implausible);
        assert_eq!(read_size(1e-7), SizeReading::Implausible);
        assert_eq!(read_size(0.0), SizeReading::Implausible);
        assert_eq!(read_size(f32::NAN), SizeReading::Implausible);
        assert_eq!(read_size(-1.0), SizeReading::Implausible);
    }
}
