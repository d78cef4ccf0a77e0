//! The level layouts we ship (`datasets/levels/`, original layouts of our
//! own), compiled into the binary so every command finds them wherever it runs.
//! `train` is the default training level; `caves` (underground) and `keep`
//! (castle) are the default unseen levels, with other configurations and themes.

use sap_envs::level::{self, Level};

/// `(name, canonical text)` of each shipped layout, training level first.
pub const SHIPPED: [(&str, &str); 3] = [
    ("train", include_str!("../levels/train.txt")),
    ("caves", include_str!("../levels/caves.txt")),
    ("keep", include_str!("../levels/keep.txt")),
];

pub const TRAIN: &str = "train";
pub const TEST: [&str; 2] = ["caves", "keep"];

/// A shipped layout by name.
pub fn shipped(name: &str) -> Option<Level> {
    let (_, text) = SHIPPED.iter().find(|(n, _)| *n == name)?;
    level::parse(text, name, Some(level::Format::Canonical)).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_layout_parses_under_its_name() {
        for (name, _) in SHIPPED {
            let l = shipped(name).unwrap_or_else(|| panic!("{name} parses"));
            assert_eq!(l.name, name);
            assert!(l.width >= 150, "{name} is a full-length level");
        }
        assert!(shipped("nowhere").is_none());
    }
}
