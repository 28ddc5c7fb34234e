//! Small enums with stable `u8` codes: one definition ([`code_enum!`](crate::code_enum)) for every
//! such enum of the system (the decision vocabulary in [`decision`](crate::decision), the message
//! codes of gdgr-msg).
//!
//! A code is what crosses a boundary (a message byte, a store field): it never changes once
//! given, and zero is never a code, so an all-zero message is caught. Convert with `TryFrom<u8>`,
//! whose error ([`UnknownCode`]) names the enum and the byte.

/// A code byte that is not one of an enum's values (the error of every `TryFrom<u8>` made by
/// [`code_enum!`](crate::code_enum)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{kind}: unknown code {code}")]
pub struct UnknownCode {
    /// The enum, e.g. `"RefusalReason"`.
    pub kind: &'static str,
    pub code: u8,
}

/// Defines a `#[repr(u8)]` enum with explicit codes: `ALL` (in code order), `code()`,
/// `TryFrom<u8>` (error [`UnknownCode`]) and `From<Self> for u8`.
///
/// With a name per variant (`Variant = 3 => "name",`) it also gets `name()`, `from_name()` and a
/// `Display` that prints the name: the spelling in files, JSON and tables.
///
/// ```
/// gdgr_core::code_enum! {
///     /// A colour.
///     pub enum Colour {
///         Red = 1 => "red",
///         Green = 2 => "green",
///     }
/// }
/// assert_eq!(Colour::try_from(2), Ok(Colour::Green));
/// assert_eq!(Colour::Red.to_string(), "red");
/// assert!(Colour::try_from(0).is_err());
/// ```
#[macro_export]
macro_rules! code_enum {
    ($(#[$meta:meta])* pub enum $name:ident {
        $($(#[$vmeta:meta])* $variant:ident = $value:literal => $label:literal,)+
    }) => {
        $crate::code_enum! {
            $(#[$meta])* pub enum $name { $($(#[$vmeta])* $variant = $value,)+ }
        }

        impl $name {
            /// The name in files, JSON and tables.
            pub const fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $label,)+
                }
            }

            /// The value whose [`name`](Self::name) is `name`.
            pub fn from_name(name: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|v| v.name() == name)
            }
        }

        impl ::core::fmt::Display for $name {
            fn fmt(&self, f: &mut ::core::fmt::Formatter<'_>) -> ::core::fmt::Result {
                f.pad(self.name())
            }
        }
    };
    ($(#[$meta:meta])* pub enum $name:ident {
        $($(#[$vmeta:meta])* $variant:ident = $value:literal,)+
    }) => {
        $(#[$meta])*
        #[repr(u8)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name {
            $($(#[$vmeta])* $variant = $value,)+
        }

        impl $name {
            /// Every value, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant,)+];

            /// The code byte (never 0).
            pub const fn code(self) -> u8 {
                self as u8
            }
        }

        impl TryFrom<u8> for $name {
            type Error = $crate::codes::UnknownCode;

            fn try_from(code: u8) -> Result<Self, $crate::codes::UnknownCode> {
                match code {
                    $($value => Ok($name::$variant),)+
                    _ => Err($crate::codes::UnknownCode { kind: stringify!($name), code }),
                }
            }
        }

        impl From<$name> for u8 {
            fn from(value: $name) -> u8 {
                value as u8
            }
        }
    };
}
