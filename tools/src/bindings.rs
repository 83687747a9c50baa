//! `hil bindings`: the wire contract for Python (ctypes) and C, generated from the Rust
//! definitions in shm-schema.
//!
//! The generator reads the schema's source files (compiled into this binary, so the output
//! always matches the schema it was built with), takes every `#[repr(C)]` struct with its
//! fields, doc comments and iceoryx2 `#[type_name]`, every `#[repr(u32)]` enum, the crate's
//! constants and the structs' associated constants, lays the structs out by the C rules (each
//! field at the next multiple of its alignment, the size rounded up to the largest alignment)
//! and checks that layout against `size_of`/`align_of` of the Rust types before it writes
//! anything. The Python module and the C header carry the service-name rule and the run tag
//! (FNV-1a) as functions; `tools/tests/bindings.rs` checks them, the generated files and every
//! field offset against the Rust side.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use shm_schema::{ControlCommand, Header, PlantState};

use crate::BadInput;

/// Options of `hil bindings`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Write the Python module (hil_wire.py) into this folder.
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Write the C header (hil_wire.h) into this folder.
    #[arg(long)]
    pub c: Option<PathBuf>,
    /// Compare instead of writing: exit 1 when a file differs from what would be generated.
    #[arg(long)]
    pub check: bool,
}

/// File name of the generated Python module.
pub const PYTHON_FILE: &str = "hil_wire.py";
/// File name of the generated C header.
pub const C_FILE: &str = "hil_wire.h";

/// The schema sources the bindings are generated from, as compiled into this binary.
const SOURCES: [(&str, &str); 5] = [
    ("lib.rs", include_str!("../../shm-schema/src/lib.rs")),
    ("names.rs", include_str!("../../shm-schema/src/names.rs")),
    ("header.rs", include_str!("../../shm-schema/src/header.rs")),
    ("state.rs", include_str!("../../shm-schema/src/state.rs")),
    (
        "command.rs",
        include_str!("../../shm-schema/src/command.rs"),
    ),
];

/// A field type of the wire structs.
#[derive(Debug, Clone, PartialEq)]
pub enum Ty {
    /// u32.
    U32,
    /// i32.
    I32,
    /// u64.
    U64,
    /// f64.
    F64,
    /// `[T; N]`.
    Array(Box<Ty>, usize),
    /// Another wire struct, by name.
    Struct(String),
}

/// One field of a wire struct, laid out.
#[derive(Debug, Clone)]
pub struct Field {
    /// Field name.
    pub name: String,
    /// Its type.
    pub ty: Ty,
    /// Doc comment (unit and meaning).
    pub doc: String,
    /// Offset from the start of the struct, bytes (C layout).
    pub offset: usize,
}

/// A constant: crate-level or associated with a struct.
#[derive(Debug, Clone)]
pub struct Const {
    /// Name.
    pub name: String,
    /// Rust type name (u32, i32, u64, usize, f64).
    pub ty: String,
    /// Value as written in the target languages.
    pub value: String,
    /// Doc comment.
    pub doc: String,
}

/// A `#[repr(C)]` wire struct.
#[derive(Debug, Clone)]
pub struct Struct {
    /// Rust name.
    pub name: String,
    /// iceoryx2 type name.
    pub type_name: String,
    /// Doc comment.
    pub doc: String,
    /// Fields in order, with offsets.
    pub fields: Vec<Field>,
    /// Associated constants (flags, fault bits).
    pub consts: Vec<Const>,
    /// Size, bytes.
    pub size: usize,
    /// Alignment, bytes.
    pub align: usize,
}

/// A `#[repr(u32)]` enum carried as a u32 field.
#[derive(Debug, Clone)]
pub struct Enum {
    /// Rust name.
    pub name: String,
    /// Doc comment.
    pub doc: String,
    /// Variants: name, value, doc.
    pub variants: Vec<(String, i64, String)>,
}

/// Everything the bindings are made of.
#[derive(Debug, Clone, Default)]
pub struct Schema {
    /// Crate-level constants.
    pub consts: Vec<Const>,
    /// Wire structs in dependency order (Header first).
    pub structs: Vec<Struct>,
    /// Enums.
    pub enums: Vec<Enum>,
}

impl Schema {
    /// The struct called `name`.
    pub fn get(&self, name: &str) -> Option<&Struct> {
        self.structs.iter().find(|s| s.name == name)
    }

    fn const_value(&self, name: &str) -> Option<&Const> {
        self.consts.iter().find(|c| c.name == name)
    }
}

fn docs(attrs: &[syn::Attribute]) -> String {
    let mut lines = Vec::new();
    for a in attrs {
        if !a.path().is_ident("doc") {
            continue;
        }
        if let syn::Meta::NameValue(nv) = &a.meta {
            if let syn::Expr::Lit(syn::ExprLit {
                lit: syn::Lit::Str(s),
                ..
            }) = &nv.value
            {
                lines.push(s.value().trim().to_string());
            }
        }
    }
    let text = lines.join(" ");
    // Rustdoc links read as plain names in the other languages.
    text.replace("[`crate::", "`")
        .replace("[`", "`")
        .replace("`]", "`")
        .replace("  ", " ")
        .trim()
        .to_string()
}

fn has_repr(attrs: &[syn::Attribute], want: &str) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("repr")
            && a.parse_args::<syn::Ident>()
                .map(|i| i == want)
                .unwrap_or(false)
    })
}

fn type_name_attr(attrs: &[syn::Attribute]) -> Option<String> {
    attrs
        .iter()
        .find(|a| a.path().is_ident("type_name"))
        .and_then(|a| a.parse_args::<syn::LitStr>().ok())
        .map(|s| s.value())
}

/// Evaluates the integer expressions the schema uses: literals, `-x`, `a << b`, `a | b`.
fn eval_int(e: &syn::Expr) -> anyhow::Result<i64> {
    match e {
        syn::Expr::Lit(syn::ExprLit {
            lit: syn::Lit::Int(i),
            ..
        }) => Ok(i.base10_parse::<i64>()?),
        syn::Expr::Paren(p) => eval_int(&p.expr),
        syn::Expr::Unary(u) if matches!(u.op, syn::UnOp::Neg(_)) => Ok(-eval_int(&u.expr)?),
        syn::Expr::Binary(b) => {
            let (l, r) = (eval_int(&b.left)?, eval_int(&b.right)?);
            match b.op {
                syn::BinOp::Shl(_) => Ok(l << r),
                syn::BinOp::BitOr(_) => Ok(l | r),
                _ => bail!("operator not handled by the generator"),
            }
        }
        _ => bail!("expression not handled by the generator"),
    }
}

fn type_ident(t: &syn::Type) -> Option<String> {
    match t {
        syn::Type::Path(p) => p.path.get_ident().map(|i| i.to_string()),
        _ => None,
    }
}

fn parse_const(c: &syn::ItemConst) -> anyhow::Result<Const> {
    let ty = type_ident(&c.ty).context("constant of a non-primitive type")?;
    let value = match ty.as_str() {
        "f64" => match &*c.expr {
            syn::Expr::Lit(syn::ExprLit {
                lit: syn::Lit::Float(f),
                ..
            }) => format!("{:?}", f.base10_parse::<f64>()?),
            _ => bail!("float constant {} is not a literal", c.ident),
        },
        _ => eval_int(&c.expr)
            .with_context(|| format!("constant {}", c.ident))?
            .to_string(),
    };
    Ok(Const {
        name: c.ident.to_string(),
        ty,
        value,
        doc: docs(&c.attrs),
    })
}

fn parse_ty(t: &syn::Type, consts: &[Const]) -> anyhow::Result<Ty> {
    match t {
        syn::Type::Array(a) => {
            let n = match &a.len {
                syn::Expr::Path(p) => {
                    let name = p.path.get_ident().context("array length path")?.to_string();
                    consts
                        .iter()
                        .find(|c| c.name == name)
                        .with_context(|| format!("array length {name} is not a schema constant"))?
                        .value
                        .parse()?
                }
                e => eval_int(e)? as usize,
            };
            Ok(Ty::Array(Box::new(parse_ty(&a.elem, consts)?), n))
        }
        _ => {
            let name = type_ident(t).context("field type is not a plain name")?;
            Ok(match name.as_str() {
                "u32" => Ty::U32,
                "i32" => Ty::I32,
                "u64" => Ty::U64,
                "f64" => Ty::F64,
                _ => Ty::Struct(name),
            })
        }
    }
}

fn size_align(ty: &Ty, structs: &[Struct]) -> anyhow::Result<(usize, usize)> {
    Ok(match ty {
        Ty::U32 | Ty::I32 => (4, 4),
        Ty::U64 | Ty::F64 => (8, 8),
        Ty::Array(t, n) => {
            let (s, a) = size_align(t, structs)?;
            (s * n, a)
        }
        Ty::Struct(name) => {
            let s = structs
                .iter()
                .find(|s| &s.name == name)
                .with_context(|| format!("field of struct type {name}, not a wire struct"))?;
            (s.size, s.align)
        }
    })
}

fn round_up(v: usize, a: usize) -> usize {
    v.div_ceil(a) * a
}

/// Reads the schema from the sources compiled into this binary and lays it out.
pub fn schema() -> anyhow::Result<Schema> {
    let mut out = Schema::default();
    let mut raw_structs = Vec::new();
    let mut assoc: BTreeMap<String, Vec<Const>> = BTreeMap::new();
    let files: Vec<(&str, syn::File)> = SOURCES
        .iter()
        .map(|(name, text)| {
            syn::parse_file(text)
                .with_context(|| format!("parsing shm-schema/src/{name}"))
                .map(|f| (*name, f))
        })
        .collect::<anyhow::Result<_>>()?;
    for (_, file) in &files {
        for item in &file.items {
            if let syn::Item::Const(c) = item {
                if matches!(c.vis, syn::Visibility::Public(_)) {
                    out.consts.push(parse_const(c)?);
                }
            }
        }
    }
    for (name, file) in &files {
        for item in &file.items {
            match item {
                syn::Item::Struct(s) if has_repr(&s.attrs, "C") => raw_structs.push((*name, s)),
                syn::Item::Enum(e) if has_repr(&e.attrs, "u32") => {
                    let variants = e
                        .variants
                        .iter()
                        .map(|v| {
                            let (_, d) = v.discriminant.as_ref().with_context(|| {
                                format!("{}::{} has no explicit value", e.ident, v.ident)
                            })?;
                            Ok((v.ident.to_string(), eval_int(d)?, docs(&v.attrs)))
                        })
                        .collect::<anyhow::Result<_>>()?;
                    out.enums.push(Enum {
                        name: e.ident.to_string(),
                        doc: docs(&e.attrs),
                        variants,
                    });
                }
                syn::Item::Impl(i) if i.trait_.is_none() => {
                    let Some(owner) = type_ident(&i.self_ty) else {
                        continue;
                    };
                    for it in &i.items {
                        if let syn::ImplItem::Const(c) = it {
                            let item = syn::ItemConst {
                                attrs: c.attrs.clone(),
                                vis: c.vis.clone(),
                                const_token: c.const_token,
                                ident: c.ident.clone(),
                                generics: c.generics.clone(),
                                colon_token: c.colon_token,
                                ty: Box::new(c.ty.clone()),
                                eq_token: c.eq_token,
                                expr: Box::new(c.expr.clone()),
                                semi_token: c.semi_token,
                            };
                            assoc
                                .entry(owner.clone())
                                .or_default()
                                .push(parse_const(&item)?);
                        }
                    }
                }
                _ => {}
            }
        }
    }
    // Lay out in dependency order: a struct whose field types are all known goes next.
    let mut pending = raw_structs;
    while !pending.is_empty() {
        let before = pending.len();
        let mut rest = Vec::new();
        for (file, s) in pending {
            let syn::Fields::Named(named) = &s.fields else {
                bail!("shm-schema/src/{file}: {} has unnamed fields", s.ident);
            };
            let tys: Vec<Ty> = named
                .named
                .iter()
                .map(|f| parse_ty(&f.ty, &out.consts))
                .collect::<anyhow::Result<_>>()?;
            if tys.iter().any(|t| size_align(t, &out.structs).is_err()) {
                rest.push((file, s));
                continue;
            }
            let (mut offset, mut align) = (0usize, 1usize);
            let mut fields = Vec::new();
            for (f, ty) in named.named.iter().zip(tys) {
                let (size, a) = size_align(&ty, &out.structs)?;
                offset = round_up(offset, a);
                align = align.max(a);
                fields.push(Field {
                    name: f.ident.as_ref().context("unnamed field")?.to_string(),
                    ty,
                    doc: docs(&f.attrs),
                    offset,
                });
                offset += size;
            }
            let name = s.ident.to_string();
            out.structs.push(Struct {
                type_name: type_name_attr(&s.attrs).with_context(|| {
                    format!("shm-schema/src/{file}: {name} has no #[type_name(...)]")
                })?,
                doc: docs(&s.attrs),
                consts: assoc.remove(&name).unwrap_or_default(),
                size: round_up(offset, align),
                align,
                fields,
                name,
            });
        }
        if rest.len() == before {
            bail!(
                "wire structs with unknown field types: {:?}",
                rest.iter()
                    .map(|(_, s)| s.ident.to_string())
                    .collect::<Vec<_>>()
            );
        }
        pending = rest;
    }
    check_against_rust(&out)?;
    Ok(out)
}

/// The generator's layout must equal the compiler's for every wire type, or nothing is written.
fn check_against_rust(s: &Schema) -> anyhow::Result<()> {
    let rust = [
        (
            "Header",
            std::mem::size_of::<Header>(),
            std::mem::align_of::<Header>(),
        ),
        (
            "PlantState",
            std::mem::size_of::<PlantState>(),
            std::mem::align_of::<PlantState>(),
        ),
        (
            "ControlCommand",
            std::mem::size_of::<ControlCommand>(),
            std::mem::align_of::<ControlCommand>(),
        ),
    ];
    for (name, size, align) in rust {
        let g = s
            .get(name)
            .with_context(|| format!("the schema sources have no #[repr(C)] {name}"))?;
        if (g.size, g.align) != (size, align) {
            bail!(
                "{name}: generator layout {} bytes align {} differs from the compiler's {size} bytes align {align}",
                g.size,
                g.align
            );
        }
    }
    if s.structs.len() != rust.len() {
        bail!(
            "the schema has {} wire structs, the generator knows {}: add the new one to check_against_rust",
            s.structs.len(),
            rust.len()
        );
    }
    Ok(())
}

fn snake_upper(name: &str) -> String {
    let mut out = String::new();
    for (i, c) in name.chars().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

fn py_str(s: &str) -> String {
    format!("{s:?}")
}

fn py_ty(t: &Ty) -> String {
    match t {
        Ty::U32 => "ctypes.c_uint32".into(),
        Ty::I32 => "ctypes.c_int32".into(),
        Ty::U64 => "ctypes.c_uint64".into(),
        Ty::F64 => "ctypes.c_double".into(),
        Ty::Array(t, n) => format!("{} * {n}", py_ty(t)),
        Ty::Struct(n) => n.clone(),
    }
}

fn rust_ty(t: &Ty) -> String {
    match t {
        Ty::U32 => "u32".into(),
        Ty::I32 => "i32".into(),
        Ty::U64 => "u64".into(),
        Ty::F64 => "f64".into(),
        Ty::Array(t, n) => format!("[{}; {n}]", rust_ty(t)),
        Ty::Struct(n) => n.clone(),
    }
}

fn wrap(text: &str, width: usize, indent: &str) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for w in text.split_whitespace() {
        if !line.is_empty() && indent.len() + line.len() + 1 + w.len() > width {
            lines.push(format!("{indent}{line}"));
            line.clear();
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(w);
    }
    if !line.is_empty() {
        lines.push(format!("{indent}{line}"));
    }
    lines
}

/// The Python module (ctypes).
pub fn python(s: &Schema) -> anyhow::Result<String> {
    let version = s
        .const_value("SCHEMA_VERSION")
        .context("no SCHEMA_VERSION")?
        .value
        .clone();
    let mut o = String::new();
    o += "# Generated by `hil bindings` from the Rust definitions in shm-schema/src.\n";
    o += "# Do not edit: change the Rust types (and SCHEMA_VERSION), then run\n";
    o += "# `hil bindings --python tools/python/hil_client --c tools/c`.\n";
    o += &format!(
        "\"\"\"The hil wire contract, version {version}: ctypes mirrors of the shared-memory payloads.\n\n\
         Units are SI unless a field name says otherwise; each class's FIELD_DOCS holds the\n\
         meaning and unit of every field. TYPE_NAME, SIZE and ALIGNMENT are what iceoryx2\n\
         matches a service's payload on.\n\"\"\"\n\n"
    );
    o += "import ctypes\nimport enum\n\n";
    for c in &s.consts {
        o += &format!("{} = {}\n", c.name, c.value);
        o += &format!("\"\"\"{}\"\"\"\n\n", c.doc.replace('"', "'"));
    }
    for e in &s.enums {
        o += &format!("\nclass {}(enum.IntEnum):\n", e.name);
        o += &format!("    \"\"\"{}\"\"\"\n\n", e.doc.replace('"', "'"));
        for (n, v, d) in &e.variants {
            for l in wrap(d, 96, "    # ") {
                o += &format!("{l}\n");
            }
            o += &format!("    {} = {v}\n", snake_upper(n));
        }
        o += "\n";
    }
    for st in &s.structs {
        o += &format!("\nclass {}(ctypes.Structure):\n", st.name);
        o += &format!("    \"\"\"{}\"\"\"\n\n", st.doc.replace('"', "'"));
        o += "    _fields_ = [\n";
        for f in &st.fields {
            for l in wrap(&f.doc, 96, "        # ") {
                o += &format!("{l}\n");
            }
            o += &format!("        ({}, {}),\n", py_str(&f.name), py_ty(&f.ty));
        }
        o += "    ]\n\n";
        o += &format!("    TYPE_NAME = {}\n", py_str(&st.type_name));
        o += &format!("    SIZE = {}\n", st.size);
        o += &format!("    ALIGNMENT = {}\n", st.align);
        o += "    OFFSETS = {\n";
        for f in &st.fields {
            o += &format!("        {}: {},\n", py_str(&f.name), f.offset);
        }
        o += "    }\n";
        o += "    FIELD_DOCS = {\n";
        for f in &st.fields {
            o += &format!(
                "        {}: {},\n",
                py_str(&f.name),
                py_str(&format!("{}: {}", rust_ty(&f.ty), f.doc))
            );
        }
        o += "    }\n";
        for c in &st.consts {
            for l in wrap(&c.doc, 96, "    # ") {
                o += &format!("{l}\n");
            }
            o += &format!("    {} = {}\n", c.name, c.value);
        }
        o += "\n    @staticmethod\n    def type_name() -> str:\n";
        o += "        \"\"\"The iceoryx2 type name (iceoryx2's Python API looks for this method).\"\"\"\n";
        o += &format!("        return {}\n\n", py_str(&st.type_name));
    }
    o += PY_NAMES;
    o += "\n\ndef _check_layout() -> None:\n";
    o += "    for t in (";
    o += &s
        .structs
        .iter()
        .map(|st| st.name.clone())
        .collect::<Vec<_>>()
        .join(", ");
    o += ",):\n";
    o += "        assert ctypes.sizeof(t) == t.SIZE, (t.__name__, ctypes.sizeof(t), t.SIZE)\n";
    o += "        assert ctypes.alignment(t) == t.ALIGNMENT, (t.__name__, ctypes.alignment(t))\n";
    o += "        for name, off in t.OFFSETS.items():\n";
    o += "            assert getattr(t, name).offset == off, (t.__name__, name)\n\n\n";
    o += "_check_layout()\n";
    Ok(o)
}

const PY_NAMES: &str = r#"
_RUN_ID_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_")


def validate_run_id(run_id: str) -> None:
    """Raises ValueError unless run_id is 1 to RUN_ID_MAX_LEN bytes of ASCII letters, digits,
    '-' and '_' (the plant's rule)."""
    if not 1 <= len(run_id.encode()) <= RUN_ID_MAX_LEN:
        raise ValueError(
            f"run id '{run_id}' has {len(run_id.encode())} bytes; allowed: 1 to {RUN_ID_MAX_LEN}"
        )
    for c in run_id:
        if c not in _RUN_ID_CHARS:
            raise ValueError(
                f"run id '{run_id}' contains '{c}'; allowed: ASCII letters, digits, '-' and '_'"
            )


def service_names(run_id: str) -> dict:
    """The run's four iceoryx2 service names: state, command, state_event, command_event."""
    validate_run_id(run_id)
    base = f"hil/v{SCHEMA_VERSION}/{run_id}"
    return {
        "state": f"{base}/plant_state",
        "command": f"{base}/control_command",
        "state_event": f"{base}/plant_state_event",
        "command_event": f"{base}/control_command_event",
    }


def run_tag(run_id: str) -> int:
    """The 32-bit tag every header of the run carries (FNV-1a over the run id's bytes)."""
    h = 0x811C9DC5
    for b in run_id.encode():
        h ^= b
        h = (h * 0x01000193) & 0xFFFFFFFF
    return h
"#;

fn c_ty(t: &Ty) -> (String, String) {
    match t {
        Ty::U32 => ("uint32_t".into(), String::new()),
        Ty::I32 => ("int32_t".into(), String::new()),
        Ty::U64 => ("uint64_t".into(), String::new()),
        Ty::F64 => ("double".into(), String::new()),
        Ty::Array(t, n) => {
            let (b, s) = c_ty(t);
            (b, format!("[{n}]{s}"))
        }
        Ty::Struct(n) => (format!("hil_{n}"), String::new()),
    }
}

fn c_value(c: &Const) -> String {
    match c.ty.as_str() {
        "f64" => c.value.clone(),
        "u32" | "usize" => format!("{}u", c.value),
        "u64" => format!("{}ull", c.value),
        _ => format!("({})", c.value),
    }
}

/// The C header (C11).
pub fn c_header(s: &Schema) -> anyhow::Result<String> {
    let mut o = String::new();
    o += "/* Generated by `hil bindings` from the Rust definitions in shm-schema/src.\n";
    o += " * Do not edit: change the Rust types (and SCHEMA_VERSION), then run\n";
    o += " * `hil bindings --python tools/python/hil_client --c tools/c`.\n *\n";
    o += " * The hil wire contract: the shared-memory payloads exchanged by the plant and a\n";
    o += " * controller over iceoryx2. Units are SI unless a field name says otherwise. */\n";
    o += "#ifndef HIL_WIRE_H\n#define HIL_WIRE_H\n\n";
    o += "#include <stddef.h>\n#include <stdint.h>\n#include <stdio.h>\n\n";
    for c in &s.consts {
        for l in wrap(&c.doc, 96, "// ") {
            o += &format!("{l}\n");
        }
        o += &format!("#define HIL_{} {}\n\n", c.name, c_value(c));
    }
    for e in &s.enums {
        for l in wrap(&e.doc, 96, "// ") {
            o += &format!("{l}\n");
        }
        o += &format!("typedef enum hil_{} {{\n", e.name);
        for (n, v, d) in &e.variants {
            for l in wrap(d, 96, "    // ") {
                o += &format!("{l}\n");
            }
            o += &format!(
                "    HIL_{}_{} = {v},\n",
                snake_upper(&e.name),
                snake_upper(n)
            );
        }
        o += &format!("}} hil_{};\n\n", e.name);
    }
    for st in &s.structs {
        let up = snake_upper(&st.name);
        for l in wrap(&st.doc, 96, "// ") {
            o += &format!("{l}\n");
        }
        o += &format!("typedef struct hil_{} {{\n", st.name);
        for f in &st.fields {
            for l in wrap(&f.doc, 96, "    // ") {
                o += &format!("{l}\n");
            }
            let (base, suffix) = c_ty(&f.ty);
            o += &format!("    {base} {}{suffix};\n", f.name);
        }
        o += &format!("}} hil_{};\n\n", st.name);
        o += &format!(
            "/* iceoryx2 type name of hil_{}. */\n#define HIL_{up}_TYPE_NAME {}\n",
            st.name,
            py_str(&st.type_name)
        );
        for c in &st.consts {
            for l in wrap(&c.doc, 96, "// ") {
                o += &format!("{l}\n");
            }
            o += &format!("#define HIL_{up}_{} {}\n", c.name, c_value(c));
        }
        o += &format!(
            "_Static_assert(sizeof(hil_{n}) == {}, \"hil_{n} size\");\n",
            st.size,
            n = st.name
        );
        o += &format!(
            "_Static_assert(_Alignof(hil_{n}) == {}, \"hil_{n} alignment\");\n",
            st.align,
            n = st.name
        );
        for f in &st.fields {
            o += &format!(
                "_Static_assert(offsetof(hil_{n}, {f}) == {}, \"hil_{n}.{f} offset\");\n",
                f.offset,
                n = st.name,
                f = f.name
            );
        }
        o += "\n";
    }
    o += C_NAMES;
    o += "\n#endif /* HIL_WIRE_H */\n";
    Ok(o)
}

const C_NAMES: &str = r#"/* Service-name suffixes; a run's service is "hil/v<SCHEMA_VERSION>/<run id>/<suffix>". */
#define HIL_SERVICE_STATE "plant_state"
#define HIL_SERVICE_COMMAND "control_command"
#define HIL_SERVICE_STATE_EVENT "plant_state_event"
#define HIL_SERVICE_COMMAND_EVENT "control_command_event"

/* Writes the service name of run_id with suffix into buf (at most n bytes, NUL included).
 * Returns the length snprintf returns: a value >= n means buf was too small. */
static inline int hil_service_name(char *buf, size_t n, const char *run_id, const char *suffix) {
    return snprintf(buf, n, "hil/v%u/%s/%s", (unsigned)HIL_SCHEMA_VERSION, run_id, suffix);
}

/* The 32-bit tag every header of the run carries (FNV-1a over the run id's bytes). */
static inline uint32_t hil_run_tag(const char *run_id) {
    uint32_t h = 0x811c9dc5u;
    for (const unsigned char *p = (const unsigned char *)run_id; *p; ++p) {
        h ^= (uint32_t)*p;
        h *= 0x01000193u;
    }
    return h;
}
"#;

fn write_or_check(dir: &Path, file: &str, text: &str, check: bool) -> anyhow::Result<bool> {
    let path = dir.join(file);
    if check {
        let have = std::fs::read_to_string(&path).unwrap_or_default();
        if have != text {
            eprintln!(
                "hil bindings: {} differs from what the schema generates; run `hil bindings` to regenerate",
                path.display()
            );
            return Ok(false);
        }
        return Ok(true);
    }
    if !dir.is_dir() {
        return Err(anyhow::Error::new(BadInput(format!(
            "{}: not a directory",
            dir.display()
        ))));
    }
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("hil bindings: wrote {}", path.display());
    Ok(true)
}

/// Runs the subcommand.
pub fn main(args: Args) -> anyhow::Result<ExitCode> {
    if args.python.is_none() && args.c.is_none() {
        return Err(anyhow::Error::new(BadInput(
            "give --python DIR, --c DIR or both (the folders to write hil_wire.py and hil_wire.h into)"
                .into(),
        )));
    }
    let s = schema()?;
    let mut same = true;
    if let Some(d) = &args.python {
        same &= write_or_check(d, PYTHON_FILE, &python(&s)?, args.check)?;
    }
    if let Some(d) = &args.c {
        same &= write_or_check(d, C_FILE, &c_header(&s)?, args.check)?;
    }
    Ok(ExitCode::from(if same {
        crate::exit::OK
    } else {
        crate::exit::FAULT
    }))
}
