//! One way to name the members of a closed set, for the CLI, configuration and errors.

/// The names of a closed set: `ALL`, `name()`, `Display` and a `FromStr` whose error lists the
/// known names. `$what` reads after "is not" (`"a guide source"`).
macro_rules! named_enum {
    ($kind:ident, $what:literal, [$($variant:ident => $name:literal),+ $(,)?]) => {
        impl $kind {
            pub const ALL: &'static [$kind] = &[$($kind::$variant),+];

            pub fn name(self) -> &'static str {
                match self {
                    $($kind::$variant => $name),+
                }
            }
        }

        impl std::fmt::Display for $kind {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl std::str::FromStr for $kind {
            type Err = String;
            fn from_str(s: &str) -> std::result::Result<Self, String> {
                Self::ALL.iter().copied().find(|k| k.name() == s).ok_or_else(|| {
                    let known: Vec<&str> = Self::ALL.iter().map(|k| k.name()).collect();
                    format!(concat!("'{}' is not ", $what, " (known: {})"), s, known.join(", "))
                })
            }
        }
    };
}
pub(crate) use named_enum;
