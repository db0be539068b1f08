//! The one place where core errors become Python exceptions (those of `pbvr.errors`).

use pyo3::prelude::*;

fn raise(class: &str, message: String) -> PyErr {
    Python::attach(|py| {
        match py.import("pbvr.errors").and_then(|m| m.getattr(class)) {
            Ok(cls) => match cls.call1((message.clone(),)) {
                Ok(exc) => PyErr::from_value(exc),
                Err(e) => e,
            },
            Err(_) => pyo3::exceptions::PyValueError::new_err(message),
        }
    })
}

pub fn core_error(e: pbvr_core::Error) -> PyErr {
    match e {
        pbvr_core::Error::Mesh(m) => raise("MeshError", m),
        pbvr_core::Error::Field(m) => raise("FieldError", m),
        pbvr_core::Error::Invalid(m) => raise("OptionError", m),
    }
}

pub fn option_error(message: String) -> PyErr {
    raise("OptionError", message)
}
