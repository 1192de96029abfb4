//! Small helpers over hdf5-metno shared by the robomimic and ALOHA modules:
//! reading numeric datasets as f32 whatever their on-disk type, string
//! attributes in any of the encodings h5py produces, and NUL-padded
//! fixed-length string lists (robomimic filter keys).

use std::path::Path;

use hdf5::types::{FixedAscii, TypeDescriptor, VarLenAscii, VarLenUnicode};
use hdf5::{Dataset as H5Dataset, Group, Location as H5Location};

use crate::error::{DataError, Location, Result};

pub fn h5err(context: impl Into<String>) -> impl FnOnce(hdf5::Error) -> DataError {
    let context = context.into();
    move |e| DataError::runtime(context, e)
}

/// Why file locking is off: demo-score writes HDF5 only to private temporary
/// paths that are renamed into place, so HDF5's advisory lock protects nothing;
/// and since the C library opens files without close-on-exec, a lock taken
/// while any thread spawns a process (a benchmark's Python reference, a test's
/// CLI run) lives on in that child and makes later opens of the file fail.
fn options() -> hdf5::FileBuilder {
    let mut b = hdf5::File::with_options();
    b.with_fapl(|p| p.file_locking(false));
    b
}

/// Open read-only (file locking off, see [`options`]), under the watchdog:
/// opening reads the root group's metadata.
pub fn open_ro(path: &Path) -> hdf5::Result<hdf5::File> {
    let _g = crate::h5_watchdog::guard(path, "opening the file");
    options().open(path)
}

/// Open read-write (file locking off).
pub fn open_rw(path: &Path) -> hdf5::Result<hdf5::File> {
    options().open_rw(path)
}

/// Before HDF5 edits a copied file in place (a label, a filter key), reserve
/// `bytes` of disk past its end (the size unchanged): what the edit appends
/// then lands in blocks already allocated, so a disk that fills meanwhile is
/// this error, naming the file, not a crash inside HDF5 (see [`MemoryFile`]).
/// Filesystems without `fallocate` go on unreserved.
pub fn reserve_tail(path: &Path, bytes: u64) -> Result<()> {
    use std::os::fd::AsRawFd;
    let what = || format!("reserving space to edit {}", path.display());
    let f = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(|e| DataError::io(what(), e))?;
    let len = f.metadata().map_err(|e| DataError::io(what(), e))?.len();
    // SAFETY: a valid open descriptor; the range lies past the end, and
    // FALLOC_FL_KEEP_SIZE leaves the file's contents and size as they are.
    let rc = unsafe {
        libc::fallocate(
            f.as_raw_fd(),
            libc::FALLOC_FL_KEEP_SIZE,
            len as libc::off_t,
            bytes as libc::off_t,
        )
    };
    if rc != 0 {
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() != Some(libc::EOPNOTSUPP) {
            return Err(DataError::io(what(), e));
        }
    }
    Ok(())
}

/// A new HDF5 file built in memory (HDF5's core driver, no backing file)
/// and put on disk by one plain write in [`MemoryFile::finish`]. Why: when
/// the disk fills in the middle of a write, the HDF5 library crashes (a
/// segfault closing the half-written file, in `H5D__flush_all_cb`) instead
/// of returning an error; in memory it cannot meet a full disk, and the one
/// write to disk is Rust's, which reports it as an error naming the file.
/// The cost: the file's size in memory while it is written.
pub struct MemoryFile {
    file: hdf5::File,
    path: std::path::PathBuf,
}

impl MemoryFile {
    /// Start the file that `finish` writes to `path`.
    pub fn create(path: &Path) -> Result<MemoryFile> {
        let file = hdf5::File::with_options()
            .with_fapl(|p| p.core_options(1 << 20, false))
            .create(path)
            .map_err(h5err(format!("creating {}", path.display())))?;
        Ok(MemoryFile {
            file,
            path: path.to_path_buf(),
        })
    }

    /// The file, to write into.
    pub fn file(&self) -> &hdf5::File {
        &self.file
    }

    /// Close the in-memory file and write its image to the path.
    pub fn finish(self) -> Result<()> {
        let what = || format!("writing {}", self.path.display());
        self.file.flush().map_err(h5err(what()))?;
        let id = self.file.id();
        let image = hdf5::sync::sync(|| -> std::result::Result<Vec<u8>, String> {
            // SAFETY: `id` is this open file's; a null buffer asks for the size,
            // then the buffer of that size is filled.
            let n = unsafe { hdf5_sys::h5f::H5Fget_file_image(id, std::ptr::null_mut(), 0) };
            if n < 0 {
                return Err("HDF5 could not give the file's image".into());
            }
            let mut buf = vec![0u8; n as usize];
            let got =
                unsafe { hdf5_sys::h5f::H5Fget_file_image(id, buf.as_mut_ptr().cast(), buf.len()) };
            if got != n {
                return Err("HDF5 gave a short file image".into());
            }
            Ok(buf)
        })
        .map_err(|e| DataError::runtime(what(), e))?;
        drop(self.file);
        std::fs::write(&self.path, &image).map_err(|e| DataError::io(what(), e))
    }
}

pub fn open_read(path: &Path) -> Result<hdf5::File> {
    open_ro(path)
        .map_err(|e| DataError::bad(Location::file(path), format!("cannot open as HDF5: {e}")))
}

/// The dtype name demo-score records for an HDF5 numeric type, or `None` for
/// non-numeric types (strings, compounds, ...).
pub fn dtype_name(ds: &H5Dataset) -> Option<String> {
    let td = ds.dtype().ok()?.to_descriptor().ok()?;
    Some(match td {
        TypeDescriptor::Float(s) => format!("float{}", s as usize * 8),
        TypeDescriptor::Integer(s) => format!("int{}", s as usize * 8),
        TypeDescriptor::Unsigned(s) => format!("uint{}", s as usize * 8),
        TypeDescriptor::Boolean => "bool".into(),
        TypeDescriptor::Enum(e) if is_bool_enum(&e) => "bool".into(),
        _ => return None,
    })
}

/// Read a numeric dataset as f32, converting from its stored type.
pub fn read_f32(ds: &H5Dataset, at: &Location) -> Result<Vec<f32>> {
    let dtype =
        dtype_name(ds).ok_or_else(|| DataError::bad(at.clone(), "not a numeric dataset"))?;
    let read = |e: hdf5::Error| DataError::bad(at.clone(), format!("cannot read: {e}"));
    Ok(match dtype.as_str() {
        "float32" => ds.read_raw::<f32>().map_err(read)?,
        "float64" | "float16" => ds
            .read_raw::<f64>()
            .map_err(read)?
            .into_iter()
            .map(|v| v as f32)
            .collect(),
        "bool" => ds
            .read_raw::<bool>()
            .map_err(read)?
            .into_iter()
            .map(|v| v as u8 as f32)
            .collect(),
        _ => ds
            .read_raw::<i64>()
            .map_err(read)?
            .into_iter()
            .map(|v| v as f32)
            .collect(),
    })
}

/// Frames and per-frame width of a (T,) or (T, d) dataset; `None` for others.
pub fn frame_shape(ds: &H5Dataset) -> Option<(usize, usize)> {
    match ds.shape().as_slice() {
        [t] => Some((*t, 1)),
        [t, d] => Some((*t, *d)),
        _ => None,
    }
}

/// h5py stores numpy bools as an enum {FALSE, TRUE}.
fn is_bool_enum(e: &hdf5::types::EnumType) -> bool {
    e.members.len() == 2
        && e.members
            .iter()
            .all(|m| m.name.eq_ignore_ascii_case("false") || m.name.eq_ignore_ascii_case("true"))
}

/// A string attribute, whatever encoding h5py used.
pub fn string_attr(loc: &H5Location, name: &str) -> Option<String> {
    // Variable-length strings live in the global heap, where a corrupt file
    // can make HDF5 loop forever: bounded by the watchdog.
    let _g = crate::h5_watchdog::guard(
        Path::new(&loc.filename()),
        &format!("reading the string attribute {name:?} of {}", loc.name()),
    );
    let attr = loc.attr(name).ok()?;
    if let Ok(s) = attr.read_scalar::<VarLenUnicode>() {
        return Some(s.as_str().to_string());
    }
    if let Ok(s) = attr.read_scalar::<VarLenAscii>() {
        return Some(s.as_str().to_string());
    }
    attr.read_scalar::<FixedAscii<4096>>()
        .ok()
        .map(|s| s.as_str().to_string())
}

/// A numeric (or boolean) scalar attribute as f64.
pub fn number_attr(loc: &H5Location, name: &str) -> Option<f64> {
    // A damaged file can give any attribute a variable-length type.
    let _g = crate::h5_watchdog::guard(
        Path::new(&loc.filename()),
        &format!("reading the attribute {name:?} of {}", loc.name()),
    );
    let attr = loc.attr(name).ok()?;
    let td = attr.dtype().ok()?.to_descriptor().ok()?;
    match td {
        TypeDescriptor::Boolean => attr.read_scalar::<bool>().ok().map(|b| b as u8 as f64),
        TypeDescriptor::Enum(e) if is_bool_enum(&e) => {
            attr.read_scalar::<bool>().ok().map(|b| b as u8 as f64)
        }
        TypeDescriptor::Float(_) | TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => {
            attr.read_scalar::<f64>().ok()
        }
        _ => None,
    }
}

pub fn write_string_attr(loc: &H5Location, name: &str, value: &str) -> Result<()> {
    if loc.attr(name).is_ok() {
        loc.delete_attr(name)
            .map_err(h5err(format!("replacing attribute {name}")))?;
    }
    let v: VarLenUnicode = value
        .parse()
        .map_err(|e| DataError::runtime(format!("attribute {name}"), e))?;
    loc.new_attr::<VarLenUnicode>()
        .create(name)
        .and_then(|a| a.write_scalar(&v))
        .map_err(h5err(format!("writing attribute {name}")))
}

pub fn write_number_attr<T: hdf5::H5Type>(loc: &H5Location, name: &str, value: T) -> Result<()> {
    if loc.attr(name).is_ok() {
        loc.delete_attr(name)
            .map_err(h5err(format!("replacing attribute {name}")))?;
    }
    loc.new_attr::<T>()
        .create(name)
        .and_then(|a| a.write_scalar(&value))
        .map_err(h5err(format!("writing attribute {name}")))
}

/// Read a 1-D list of strings (fixed or variable length).
pub fn read_string_list(ds: &H5Dataset) -> Option<Vec<String>> {
    let _g = crate::h5_watchdog::guard(
        Path::new(&ds.filename()),
        &format!("reading the string list {}", ds.name()),
    );
    if let Ok(v) = ds.read_raw::<FixedAscii<1024>>() {
        return Some(v.iter().map(|s| s.as_str().to_string()).collect());
    }
    if let Ok(v) = ds.read_raw::<VarLenUnicode>() {
        return Some(v.iter().map(|s| s.as_str().to_string()).collect());
    }
    ds.read_raw::<VarLenAscii>()
        .ok()
        .map(|v| v.iter().map(|s| s.as_str().to_string()).collect())
}

/// Write `names` as robomimic (numpy `dtype='S'`) does: fixed-length ASCII,
/// NUL-padded, item size = the longest name.
pub fn write_string_list(group: &Group, name: &str, names: &[String]) -> Result<()> {
    if group.link_exists(name) {
        group
            .unlink(name)
            .map_err(h5err(format!("replacing {name}")))?;
    }
    let width = names.iter().map(|n| n.len()).max().unwrap_or(1).max(1);
    if width > 1024 || names.iter().any(|n| !n.is_ascii()) {
        return Err(DataError::runtime(
            format!("writing {name}"),
            "names must be ASCII and at most 1024 bytes",
        ));
    }
    let values: Vec<FixedAscii<1024>> = names
        .iter()
        .map(|n| {
            FixedAscii::from_ascii(n.as_bytes())
                .map_err(|e| DataError::runtime(format!("writing {name}"), e))
        })
        .collect::<Result<_>>()?;
    group
        .new_dataset_builder()
        .with_data_as(values.as_slice(), &TypeDescriptor::FixedAscii(width))
        .create(name)
        .map_err(h5err(format!("writing {name}")))?;
    Ok(())
}

/// Create `path` (a/b/c) as a dataset of f32/f64/i64/bool values shaped (T,) or (T, d).
pub fn write_numeric(
    group: &Group,
    name: &str,
    values: &[f32],
    frames: usize,
    dims: usize,
    dtype: &str,
    shape_1d: bool,
) -> Result<()> {
    let ctx = || format!("writing dataset {name}");
    let builder = group.new_dataset_builder();
    let shape: Vec<usize> = if shape_1d {
        vec![frames]
    } else {
        vec![frames, dims]
    };
    macro_rules! write_as {
        ($t:ty, $conv:expr) => {{
            let data: Vec<$t> = values.iter().map($conv).collect();
            let arr = ndarray::ArrayViewD::from_shape(ndarray::IxDyn(&shape), &data)
                .map_err(|e| DataError::runtime(ctx(), e))?;
            builder.with_data(arr).create(name).map_err(h5err(ctx()))?;
        }};
    }
    match dtype {
        "float64" => write_as!(f64, |&v| v as f64),
        "int64" | "int32" | "int16" | "int8" | "uint8" | "uint16" | "uint32" | "uint64" => {
            write_as!(i64, |&v| v as i64)
        }
        "bool" => write_as!(bool, |&v| v != 0.0),
        _ => write_as!(f32, |&v| v),
    }
    Ok(())
}

/// Write `frames` RGB images of height × width as a uint8 (T, H, W, 3)
/// dataset, chunked one frame per chunk (as a trainer reads them: a frame at
/// a time), uncompressed like ACT's sim recordings.
pub fn write_images(
    group: &Group,
    name: &str,
    bytes: &[u8],
    frames: usize,
    height: usize,
    width: usize,
) -> Result<()> {
    let ctx = || format!("writing dataset {name}");
    if bytes.len() != frames * height * width * 3 {
        return Err(DataError::runtime(
            ctx(),
            format!(
                "{} bytes of images for {frames} frames of {height}x{width}x3",
                bytes.len()
            ),
        ));
    }
    let shape = [frames, height, width, 3];
    let arr = ndarray::ArrayViewD::from_shape(ndarray::IxDyn(&shape), bytes)
        .map_err(|e| DataError::runtime(ctx(), e))?;
    group
        .new_dataset_builder()
        .chunk([1, height, width, 3])
        .with_data(arr)
        .create(name)
        .map_err(h5err(ctx()))?;
    Ok(())
}

/// Datasets under `group` (recursively) that are not (T,) / (T, d) numeric:
/// images and the like, listed by `inspect`.
pub fn other_datasets(group: &Group, prefix: &str, out: &mut Vec<crate::model::OtherFeature>) {
    for name in group.member_names().unwrap_or_default() {
        let key = format!("{prefix}{name}");
        if let Ok(g) = group.group(&name) {
            other_datasets(&g, &format!("{key}/"), out);
        } else if let Ok(d) = group.dataset(&name) {
            if dtype_name(&d).is_none() || frame_shape(&d).is_none() {
                let dtype = dtype_name(&d).unwrap_or_else(|| "other".into());
                out.push(crate::model::OtherFeature {
                    key,
                    dtype,
                    shape: d.shape().into_iter().skip(1).collect(),
                });
            }
        }
    }
}

/// demo-score's episode labels as attributes (`success`, `strategy`,
/// `checkpoint`), read back by the robomimic and ALOHA readers.
pub fn write_episode_labels(loc: &H5Location, ep: &crate::model::Episode) -> Result<()> {
    if let Some(s) = ep.success {
        write_number_attr(loc, "success", s as f64)?;
    }
    if let Some(s) = &ep.strategy {
        write_string_attr(loc, "strategy", s)?;
    }
    if let Some(c) = &ep.checkpoint {
        write_string_attr(loc, "checkpoint", c)?;
    }
    Ok(())
}
