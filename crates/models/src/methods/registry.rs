//! The method registry: every forecasting method of the workspace declared once, in
//! [`for_each_method!`](crate::for_each_method) — its config type (which carries its name,
//! [`MethodConfig::NAME`]), the label tables print, and its row of the paper's Table 1. The
//! CLI's dispatch by name (`--method`), [`METHODS`], [`label`] and `table1`'s rows all read it;
//! docs/methods.md ("Adding a method") says what else a new method needs.

use crate::MethodConfig;

/// What the registry says of a method besides its config type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MethodInfo {
    /// The name ([`MethodConfig::NAME`]): `--method`, run metadata, forecast files.
    pub name: &'static str,
    /// The label tables and plots print.
    pub label: &'static str,
    /// The label of its row in `table1` (the paper's wording for the paper's methods).
    pub table1_label: &'static str,
    /// The paper's Table 1 figures, (MPJPE, MPJVE) in mm on AssemblyHands, Ego-Exo4D and
    /// EgoMe-pose; empty for the sanity baselines the paper lacks.
    pub paper: &'static [(f64, f64)],
}

/// Calls the macro `$callback` with `($($extra)*)` followed by one entry per method, in the order
/// tables list them (Table 1's, then the sanity baselines the paper lacks):
/// `config type => "label", "Table 1 label", [paper figures];`. This list is the registry: a new
/// method is one line here (docs/methods.md).
#[macro_export]
macro_rules! for_each_method {
    ($($callback:ident)::+ ! ( $($extra:tt)* )) => {
        $($callback)::+! { ($($extra)*)
            $crate::methods::RandomUniformConfig => "Random", "Random Forecasting",
                [(745.35, 383.80), (736.80, 393.63), (794.00, 397.77)];
            $crate::methods::UsstConfig => "USST", "USST",
                [(52.58, 19.75), (63.07, 22.99), (71.93, 73.67)];
            $crate::methods::GcbcConfig => "GCBC", "GCBC",
                [(45.38, 12.13), (49.97, 21.86), (63.43, 71.45)];
            $crate::methods::McilConfig => "MCIL", "MCIL",
                [(42.58, 11.05), (47.17, 17.53), (62.81, 70.48)];
            $crate::methods::HulcConfig => "HULC", "HULC",
                [(41.88, 9.75), (46.73, 17.34), (60.81, 69.83)];
            $crate::methods::Gr1Config => "GR-1", "GR-1",
                [(40.03, 8.69), (44.29, 16.44), (59.10, 69.03)];
            $crate::methods::ArVrmConfig => "AR-VRM", "AR-VRM",
                [(33.39, 7.86), (44.46, 16.33), (56.06, 67.66)];
            $crate::Exo2EgoPoseConfig => "Exo2EgoPose", "Our Exo2EgoPose",
                [(25.83, 6.35), (36.44, 16.06), (49.44, 61.03)];
            $crate::methods::ConstantPoseConfig => "Constant pose", "Constant pose (last valid)", [];
            $crate::methods::ConstantVelocityConfig => "Constant velocity",
                "Constant velocity (last two valid)", [];
        }
    };
}

/// Builds [`REGISTRY`] from the entries of [`for_each_method!`](crate::for_each_method).
macro_rules! registry_table {
    (() $($config:path => $label:literal, $table1:literal, [$($paper:tt)*];)*) => {
        /// Every method, in the order tables list them.
        pub const REGISTRY: &[MethodInfo] = &[$(MethodInfo {
            name: <$config as MethodConfig>::NAME,
            label: $label,
            table1_label: $table1,
            paper: &[$($paper)*],
        }),*];
    };
}
crate::for_each_method!(registry_table!());

/// The method names ([`MethodConfig::NAME`]) in the order tables list them.
pub const METHODS: [&str; REGISTRY.len()] = {
    let mut names = [""; REGISTRY.len()];
    let mut i = 0;
    while i < names.len() {
        names[i] = REGISTRY[i].name;
        i += 1;
    }
    names
};

/// The registry's entry of the method called `name`.
pub fn info(name: &str) -> Option<&'static MethodInfo> {
    REGISTRY.iter().find(|m| m.name == name)
}

/// The name tables print for method `name` (one of [`METHODS`]; other names print as given).
pub fn label(name: &str) -> &str {
    info(name).map_or(name, |m| m.label)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_is_listed_once_with_a_label() {
        for (i, m) in REGISTRY.iter().enumerate() {
            assert!(!m.name.is_empty() && !m.label.is_empty() && !m.table1_label.is_empty(), "{m:?}");
            assert!(REGISTRY[..i].iter().all(|o| o.name != m.name), "{} listed twice", m.name);
            assert_eq!(label(m.name), m.label);
        }
        assert_eq!(METHODS.len(), 10);
        assert_eq!(METHODS[7], "exo2egopose");
        assert_eq!(label("not-a-method"), "not-a-method");
        // The paper's methods carry its three benchmarks' figures, the sanity baselines none.
        assert!(
            REGISTRY
                .iter()
                .all(|m| m.paper.len() == 3 || (m.paper.is_empty() && m.name.starts_with("constant-")))
        );
    }
}
