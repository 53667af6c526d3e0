//! A model's Real parameter as an accessor pair into the model's parameter struct `P`: one table
//! entry holds the parameter's name, unit, the config path the model's validation names, its
//! description, and how to read and write it, so start value, getter, setter and error message
//! cannot disagree. Both bindings declare their parameters as tables of these.

/// One Real parameter of a model whose parameters live in a `P`.
pub struct RealParam<P: 'static> {
    /// The FMI variable name.
    pub name: &'static str,
    /// The unit (a name from the model's unit definitions).
    pub unit: &'static str,
    /// The field path, as the model's validation names it in errors.
    pub path: &'static str,
    /// The FMI description.
    pub description: &'static str,
    /// Reads the value.
    pub get: fn(&P) -> f64,
    /// Writes the value.
    pub set: fn(&mut P, f64),
}

// By hand: a derive would ask `P: Clone`, and the entry is only `&str`s and fn pointers.
impl<P> Clone for RealParam<P> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<P> Copy for RealParam<P> {}
