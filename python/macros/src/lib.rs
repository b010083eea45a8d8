//! `#[guarded]`: the attribute every `#[pymethods]` block and
//! `#[pyfunction]` of the spikemap bindings carries, placed *above* the pyo3
//! attribute so that it runs first. It enforces two parts of the input
//! contract by construction instead of method by method:
//!
//! * Every function body runs inside `crate::guard::call` (a
//!   `std::panic::catch_unwind`), so a Rust panic reaches Python as
//!   `spikemap.InternalError` (a `RuntimeError`) carrying the panic message,
//!   never as pyo3's `PanicException` (a `BaseException` that
//!   `except Exception` does not catch). Bodies returning `T` rather than
//!   `PyResult<T>` are rewritten to return `PyResult<T>`.
//! * Every argument whose type is built only from integer primitives,
//!   `Option` and tuples (`usize`, `Option<u64>`, `(i64, i64)`, ...) is
//!   extracted through `crate::guard::int_arg`, so a negative or too large
//!   Python int raises `InvalidParameterError` (a `ValueError`) naming the
//!   argument, not a bare `OverflowError`. The extractors live in a hidden
//!   module emitted next to the item.

use proc_macro::TokenStream;
use proc_macro2::{Span, TokenStream as TokenStream2};
use quote::{format_ident, quote};
use syn::{
    parse_macro_input, parse_quote, FnArg, GenericArgument, Ident, ImplItem, Item, Pat,
    PathArguments, ReturnType, Signature, Type,
};

const INTS: [&str; 12] = [
    "u8", "u16", "u32", "u64", "u128", "usize", "i8", "i16", "i32", "i64", "i128", "isize",
];

/// Whether `ty` is made only of integer primitives, `Option` and tuples
/// (and holds at least one integer).
fn is_int_type(ty: &Type) -> bool {
    match ty {
        Type::Path(p) if p.qself.is_none() => {
            let Some(seg) = p.path.segments.last() else {
                return false;
            };
            let name = seg.ident.to_string();
            if p.path.segments.len() == 1 && INTS.contains(&name.as_str()) {
                return matches!(seg.arguments, PathArguments::None);
            }
            if name == "Option" {
                if let PathArguments::AngleBracketed(a) = &seg.arguments {
                    if let [GenericArgument::Type(inner)] = a.args.iter().collect::<Vec<_>>()[..] {
                        return is_int_type(inner);
                    }
                }
            }
            false
        }
        Type::Tuple(t) => !t.elems.is_empty() && t.elems.iter().all(is_int_type),
        Type::Paren(p) => is_int_type(&p.elem),
        Type::Group(g) => is_int_type(&g.elem),
        _ => false,
    }
}

fn has_from_py_with(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("pyo3")
            && a.meta
                .require_list()
                .is_ok_and(|l| l.tokens.to_string().contains("from_py_with"))
    })
}

fn returns_result(sig: &Signature) -> bool {
    match &sig.output {
        ReturnType::Default => false,
        ReturnType::Type(_, ty) => match &**ty {
            Type::Path(p) => p
                .path
                .segments
                .last()
                .is_some_and(|s| s.ident == "PyResult" || s.ident == "Result"),
            _ => false,
        },
    }
}

/// Rewrites one function: integer arguments get an extractor from `module`
/// (whose functions are appended to `extractors`), the body runs guarded.
fn rewrite_fn(
    sig: &mut Signature,
    block: &mut syn::Block,
    module: &Ident,
    extractors: &mut Vec<TokenStream2>,
) {
    let fn_name = sig.ident.to_string();
    for input in sig.inputs.iter_mut() {
        let FnArg::Typed(pt) = input else { continue };
        if !is_int_type(&pt.ty) || has_from_py_with(&pt.attrs) {
            continue;
        }
        let Pat::Ident(pi) = &*pt.pat else { continue };
        let arg = pi.ident.to_string();
        let arg = arg.trim_start_matches("r#").to_string();
        let extractor = format_ident!("{}__{}", fn_name.trim_start_matches("r#"), arg);
        let ty = &pt.ty;
        extractors.push(quote! {
            pub fn #extractor(obj: &::pyo3::Bound<'_, ::pyo3::PyAny>) -> ::pyo3::PyResult<#ty> {
                crate::guard::int_arg::<#ty>(obj, #arg)
            }
        });
        pt.attrs
            .push(parse_quote!(#[pyo3(from_py_with = #module::#extractor)]));
    }
    let body = &*block;
    let result = returns_result(sig);
    let new_block: syn::Block = if result {
        parse_quote!({ crate::guard::call(move || #body) })
    } else {
        let out = match &sig.output {
            ReturnType::Default => quote!(()),
            ReturnType::Type(_, ty) => quote!(#ty),
        };
        sig.output = parse_quote!(-> ::pyo3::PyResult<#out>);
        parse_quote!({ crate::guard::call(move || ::pyo3::PyResult::<#out>::Ok(#body)) })
    };
    *block = new_block;
}

fn type_name(ty: &Type) -> String {
    match ty {
        Type::Path(p) => p
            .path
            .segments
            .last()
            .map(|s| s.ident.to_string())
            .unwrap_or_default(),
        _ => "item".into(),
    }
}

/// See the crate docs.
#[proc_macro_attribute]
pub fn guarded(attr: TokenStream, item: TokenStream) -> TokenStream {
    if !attr.is_empty() {
        return syn::Error::new(Span::call_site(), "#[guarded] takes no arguments")
            .to_compile_error()
            .into();
    }
    let mut item = parse_macro_input!(item as Item);
    let mut extractors = Vec::new();
    let module;
    match &mut item {
        Item::Impl(imp) => {
            // Type and first method name: one type may have several blocks.
            let first = imp
                .items
                .iter()
                .find_map(|it| match it {
                    ImplItem::Fn(f) => Some(f.sig.ident.to_string()),
                    _ => None,
                })
                .unwrap_or_default();
            module = format_ident!("__guarded_args_{}_{}", type_name(&imp.self_ty), first);
            for it in imp.items.iter_mut() {
                if let ImplItem::Fn(f) = it {
                    rewrite_fn(&mut f.sig, &mut f.block, &module, &mut extractors);
                }
            }
        }
        Item::Fn(f) => {
            module = format_ident!("__guarded_args_{}", f.sig.ident);
            rewrite_fn(&mut f.sig, &mut f.block, &module, &mut extractors);
        }
        other => {
            return syn::Error::new_spanned(
                other,
                "#[guarded] goes on a #[pymethods] impl or a #[pyfunction]",
            )
            .to_compile_error()
            .into();
        }
    }
    quote! {
        #[doc(hidden)]
        #[allow(non_snake_case, dead_code)]
        mod #module {
            #(#extractors)*
        }
        #item
    }
    .into()
}
