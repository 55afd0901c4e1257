//! `cilo signature`: signatures (or log-signatures) of the paths in a .npy file.

use std::path::PathBuf;

use anyhow::{bail, Context};
use cilo::io::{read_npy, write_npy, ArrayData, NpyArray};
use pathsig::{LogSigBasis, Scalar};

/// Arguments of `cilo signature`.
#[derive(clap::Args)]
pub struct Args {
    /// Truncation depth k (levels 1..k are written).
    #[arg(long)]
    depth: usize,
    /// Write the log-signature in the Lyndon basis (iisignature's `logsig`, method 'S') instead.
    #[arg(long)]
    log: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Input paths: a C-order .npy of shape (n, d) or (B, n, d), f32 or f64.
    input: PathBuf,
    /// Output .npy of shape (B, L) in the input's dtype.
    #[arg(short, long)]
    output: PathBuf,
}

/// Runs `cilo signature`.
pub fn run(args: Args) -> anyhow::Result<()> {
    super::init_threads(args.threads)?;
    let input = read_npy(&args.input)?;
    let (batch, n, d) = match input.shape.as_slice() {
        [n, d] => (1, *n, *d),
        [b, n, d] => (*b, *n, *d),
        other => bail!(
            "{}: expected an array of shape (n, d) or (B, n, d), got shape {:?}",
            args.input.display(),
            other
        ),
    };
    let context = || {
        format!(
            "{}: paths of shape ({batch}, {n}, {d})",
            args.input.display()
        )
    };
    let out = match &input.data {
        ArrayData::F64(x) => NpyArray::from_f64(
            out_shape(&args, batch, d)?,
            compute(x, batch, d, &args).with_context(context)?,
        ),
        ArrayData::F32(x) => NpyArray::from_f32(
            out_shape(&args, batch, d)?,
            compute(x, batch, d, &args).with_context(context)?,
        ),
        other => bail!(
            "{}: unsupported dtype {}; expected float32 or float64",
            args.input.display(),
            other.dtype_name()
        ),
    };
    write_npy(&args.output, &out)?;
    Ok(())
}

fn out_shape(args: &Args, batch: usize, d: usize) -> anyhow::Result<Vec<usize>> {
    let len = if args.log {
        LogSigBasis::new(d, args.depth)?.len()
    } else {
        pathsig::sig_length(d, args.depth)?
    };
    Ok(vec![batch, len])
}

fn compute<T: Scalar>(x: &[T], batch: usize, d: usize, args: &Args) -> anyhow::Result<Vec<T>> {
    if args.log {
        Ok(LogSigBasis::new(d, args.depth)?.logsig_batch(x, batch, d)?)
    } else {
        Ok(pathsig::signature_batch(x, batch, d, args.depth)?)
    }
}
