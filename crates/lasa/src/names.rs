//! The 30 shape names of the LASA Handwriting dataset and the single-stroke / multi-model split.

/// The 30 LASA shapes, in file-name (byte-wise sorted) order; file `NAME.mat` holds shape `NAME`.
pub const SHAPE_NAMES: [&str; 30] = [
    "Angle",
    "BendedLine",
    "CShape",
    "DoubleBendedLine",
    "GShape",
    "JShape",
    "JShape_2",
    "Khamesh",
    "LShape",
    "Leaf_1",
    "Leaf_2",
    "Line",
    "Multi_Models_1",
    "Multi_Models_2",
    "Multi_Models_3",
    "Multi_Models_4",
    "NShape",
    "PShape",
    "RShape",
    "Saeghe",
    "Sharpc",
    "Sine",
    "Snake",
    "Spoon",
    "Sshape",
    "Trapezoid",
    "WShape",
    "Worm",
    "Zshape",
    "heee",
];

/// `true` for the four `Multi_Models_*` shapes (several motions with different starts in one
/// file), `false` for the 26 single-stroke shapes and for names that are not LASA shapes.
pub fn is_multi_model(name: &str) -> bool {
    name.starts_with("Multi_Models_") && SHAPE_NAMES.contains(&name)
}

/// The 26 single-stroke shapes (all but `Multi_Models_1..4`), in file-name order.
pub fn single_stroke_names() -> Vec<&'static str> {
    SHAPE_NAMES
        .iter()
        .copied()
        .filter(|n| !is_multi_model(n))
        .collect()
}

/// `true` if `name` is one of the 30 LASA shapes.
pub fn is_shape_name(name: &str) -> bool {
    SHAPE_NAMES.contains(&name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_sorted_bytewise_and_unique() {
        let mut sorted = SHAPE_NAMES.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted, SHAPE_NAMES.to_vec());
    }

    #[test]
    fn split_is_26_plus_4() {
        let single = single_stroke_names();
        assert_eq!(single.len(), 26);
        assert_eq!(single.first(), Some(&"Angle"));
        assert_eq!(single.last(), Some(&"heee"));
        assert_eq!(SHAPE_NAMES.iter().filter(|n| is_multi_model(n)).count(), 4);
        assert!(!is_multi_model("Multi_Models_5"));
        assert!(!is_multi_model("Angle"));
    }
}
