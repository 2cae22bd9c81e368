//! A bounded reader and checker of GGUF files, run before a model file reaches llama.cpp.
//!
//! llama.cpp trusts much of what a GGUF says: a zero alignment, a zero head count or a
//! `token_type` array longer than the vocabulary ends the process (an assertion or a division
//! by zero) instead of returning an error. So every file is read here first: the header, every
//! metadata value and tensor description, with every count and length bounded by the file's
//! size, then checked for what the llama architecture needs (nonzero dimensions that divide as
//! they must, tensors whose data lie inside the file, a vocabulary whose arrays agree). A file
//! that passes is handed to llama.cpp; one that does not is an error naming the file and the
//! first thing wrong with it.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

/// Metadata entries a file may hold at most.
pub const MAX_ENTRIES: u64 = 1 << 16;
/// Tensors a file may hold at most.
pub const MAX_TENSORS: u64 = 1 << 16;
/// Bytes of one string (a key, a value, a token) at most.
pub const MAX_STRING: u64 = 1 << 20;
/// Bytes of a file's metadata and tensor descriptions at most (everything before the data).
pub const MAX_HEADER: u64 = 256 << 20;

/// One metadata value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Any integer type, widened.
    Int(i128),
    /// `float32` or `float64`.
    Float(f64),
    /// `bool`.
    Bool(bool),
    /// A UTF-8 string (invalid UTF-8 is refused).
    Str(String),
    /// An array of integers (widened), floats, bools or strings; nested arrays are refused.
    Array(Vec<Value>),
}

impl Value {
    fn as_int(&self) -> Option<i128> {
        match self {
            Value::Int(i) => Some(*i),
            _ => None,
        }
    }
}

/// What a tensor description says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorInfo {
    /// Its name, e.g. `blk.0.attn_q.weight`.
    pub name: String,
    /// Its dimensions, innermost first (ggml's `ne`).
    pub dims: Vec<u64>,
    /// ggml's type number.
    pub ggml_type: u32,
    /// Where its data start, relative to the data section.
    pub offset: u64,
    /// How many bytes its data take.
    pub bytes: u64,
}

/// A read and checked GGUF file.
#[derive(Debug, Clone)]
pub struct GgufFile {
    /// Format version (2 or 3).
    pub version: u32,
    /// Every metadata entry by key.
    pub metadata: BTreeMap<String, Value>,
    /// Every tensor description, in file order.
    pub tensors: Vec<TensorInfo>,
}

/// Why a GGUF file was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct GgufError(pub String);

fn bad(msg: impl Into<String>) -> GgufError {
    GgufError(msg.into())
}

/// Block size (elements) and bytes per block of the ggml types llama.cpp reads from files.
fn type_layout(t: u32) -> Option<(u64, u64)> {
    Some(match t {
        0 => (1, 4),      // F32
        1 => (1, 2),      // F16
        2 => (32, 18),    // Q4_0
        3 => (32, 20),    // Q4_1
        6 => (32, 22),    // Q5_0
        7 => (32, 24),    // Q5_1
        8 => (32, 34),    // Q8_0
        9 => (32, 36),    // Q8_1
        10 => (256, 84),  // Q2_K
        11 => (256, 110), // Q3_K
        12 => (256, 144), // Q4_K
        13 => (256, 176), // Q5_K
        14 => (256, 210), // Q6_K
        15 => (256, 292), // Q8_K
        24 => (1, 1),     // I8
        25 => (1, 2),     // I16
        26 => (1, 4),     // I32
        27 => (1, 8),     // I64
        28 => (1, 8),     // F64
        30 => (1, 2),     // BF16
        _ => return None,
    })
}

/// A reader that never reads past the header budget.
struct Bounded<R> {
    inner: R,
    read: u64,
    limit: u64,
}

impl<R: Read> Bounded<R> {
    fn bytes(&mut self, n: u64) -> Result<Vec<u8>, GgufError> {
        if self.read.saturating_add(n) > self.limit {
            return Err(bad(format!("the metadata runs past the end of the file (or past {} MiB)", MAX_HEADER >> 20)));
        }
        let mut buf = vec![0u8; n as usize];
        self.inner.read_exact(&mut buf).map_err(|e| bad(format!("reading the metadata: {e}")))?;
        self.read += n;
        Ok(buf)
    }
    fn u8(&mut self) -> Result<u8, GgufError> {
        Ok(self.bytes(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, GgufError> {
        let b = self.bytes(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64, GgufError> {
        let b = self.bytes(8)?;
        Ok(u64::from_le_bytes(b.try_into().expect("eight bytes")))
    }
    fn string(&mut self, what: &str) -> Result<String, GgufError> {
        let n = self.u64()?;
        if n > MAX_STRING {
            return Err(bad(format!("{what} is {n} bytes long (at most {MAX_STRING})")));
        }
        String::from_utf8(self.bytes(n)?).map_err(|_| bad(format!("{what} is not UTF-8")))
    }
    fn scalar(&mut self, ty: u32, what: &str) -> Result<Value, GgufError> {
        Ok(match ty {
            0 => Value::Int(self.u8()? as i128),
            1 => Value::Int(self.u8()? as i8 as i128),
            2 => Value::Int(u16::from_le_bytes(self.bytes(2)?.try_into().expect("two bytes")) as i128),
            3 => Value::Int(i16::from_le_bytes(self.bytes(2)?.try_into().expect("two bytes")) as i128),
            4 => Value::Int(self.u32()? as i128),
            5 => Value::Int(self.u32()? as i32 as i128),
            6 => Value::Float(f32::from_bits(self.u32()?) as f64),
            7 => match self.u8()? {
                0 => Value::Bool(false),
                1 => Value::Bool(true),
                b => return Err(bad(format!("{what}: a bool stored as {b}"))),
            },
            8 => Value::Str(self.string(what)?),
            10 => Value::Int(self.u64()? as i128),
            11 => Value::Int(self.u64()? as i64 as i128),
            12 => Value::Float(f64::from_bits(self.u64()?)),
            t => return Err(bad(format!("{what}: unknown value type {t}"))),
        })
    }
}

/// The smallest number of bytes one element of value type `ty` takes, for bounding arrays.
fn min_element_bytes(ty: u32) -> u64 {
    match ty {
        0 | 1 | 7 => 1,
        2 | 3 => 2,
        4..=6 => 4,
        8 | 10..=12 => 8,
        _ => 1,
    }
}

impl GgufFile {
    /// Reads and checks the file at `path` (its data are not read, only located).
    pub fn read(path: &Path) -> Result<Self, GgufError> {
        let file = std::fs::File::open(path).map_err(|e| bad(format!("cannot open it: {e}")))?;
        let len = file.metadata().map_err(|e| bad(format!("cannot read its size: {e}")))?.len();
        let mut r = Bounded { inner: std::io::BufReader::new(file), read: 0, limit: len.min(MAX_HEADER) };
        if r.bytes(4).map_err(|_| bad("shorter than a GGUF header"))? != b"GGUF" {
            return Err(bad("not a GGUF file (the first bytes are not `GGUF`)"));
        }
        let version = r.u32()?;
        if !(2..=3).contains(&version) {
            return Err(bad(format!("GGUF version {version}; versions 2 and 3 are read")));
        }
        let n_tensors = r.u64()?;
        let n_kv = r.u64()?;
        if n_tensors > MAX_TENSORS || n_kv > MAX_ENTRIES {
            return Err(bad(format!("{n_tensors} tensors and {n_kv} metadata entries (at most {MAX_TENSORS} and {MAX_ENTRIES})")));
        }
        let mut metadata = BTreeMap::new();
        for _ in 0..n_kv {
            let key = r.string("a metadata key")?;
            let ty = r.u32()?;
            let value = if ty == 9 {
                let elem = r.u32()?;
                let n = r.u64()?;
                if elem == 9 {
                    return Err(bad(format!("{key}: arrays of arrays are not read")));
                }
                // Every element takes at least a byte or more: the count cannot exceed what is left.
                if n.saturating_mul(min_element_bytes(elem)) > r.limit.saturating_sub(r.read) {
                    return Err(bad(format!("{key}: an array of {n} elements does not fit in the file")));
                }
                let mut items = Vec::with_capacity(n.min(1 << 20) as usize);
                for _ in 0..n {
                    items.push(r.scalar(elem, &key)?);
                }
                Value::Array(items)
            } else {
                r.scalar(ty, &key)?
            };
            if metadata.insert(key.clone(), value).is_some() {
                return Err(bad(format!("the key {key} appears twice")));
            }
        }
        let alignment = match metadata.get("general.alignment") {
            None => 32,
            Some(Value::Int(a)) if *a > 0 && (*a as u64).is_power_of_two() && *a <= 1 << 16 => *a as u64,
            Some(v) => return Err(bad(format!("general.alignment is {v:?}: it must be a power of two"))),
        };
        let mut tensors = Vec::with_capacity(n_tensors as usize);
        for _ in 0..n_tensors {
            let name = r.string("a tensor name")?;
            let n_dims = r.u32()?;
            if n_dims == 0 || n_dims > 4 {
                return Err(bad(format!("tensor {name} has {n_dims} dimensions (1 to 4)")));
            }
            let mut dims = Vec::with_capacity(n_dims as usize);
            for _ in 0..n_dims {
                dims.push(r.u64()?);
            }
            let ggml_type = r.u32()?;
            let offset = r.u64()?;
            let (block, block_bytes) =
                type_layout(ggml_type).ok_or_else(|| bad(format!("tensor {name} has ggml type {ggml_type}, which is not read")))?;
            let elements = dims.iter().try_fold(1u64, |acc, &d| if d == 0 { None } else { acc.checked_mul(d) });
            let elements = elements.ok_or_else(|| bad(format!("tensor {name} has dimensions {dims:?}: zero or too large")))?;
            if dims[0] % block != 0 {
                return Err(bad(format!("tensor {name}: its rows of {} elements are not whole blocks of {block}", dims[0])));
            }
            let bytes = (elements / block).checked_mul(block_bytes).ok_or_else(|| bad(format!("tensor {name} is too large")))?;
            if offset % alignment != 0 {
                return Err(bad(format!("tensor {name} starts at {offset}, not a multiple of the alignment {alignment}")));
            }
            tensors.push(TensorInfo { name, dims, ggml_type, offset, bytes });
        }
        let data_start = r.read.div_ceil(alignment) * alignment;
        for t in &tensors {
            let end = data_start.checked_add(t.offset).and_then(|s| s.checked_add(t.bytes));
            if end.is_none_or(|e| e > len) {
                return Err(bad(format!(
                    "tensor {}'s data ({} bytes at {}) lie past the end of the {len}-byte file",
                    t.name, t.bytes, t.offset
                )));
            }
        }
        let file = GgufFile { version, metadata, tensors };
        file.check_model()?;
        Ok(file)
    }

    fn int(&self, key: &str) -> Result<i128, GgufError> {
        self.metadata.get(key).and_then(Value::as_int).ok_or_else(|| bad(format!("{key} is missing or not an integer")))
    }

    fn positive(&self, key: &str) -> Result<u64, GgufError> {
        match self.int(key)? {
            v if v > 0 && v <= u32::MAX as i128 => Ok(v as u64),
            v => Err(bad(format!("{key} is {v}: it must be positive"))),
        }
    }

    /// A string metadata value.
    pub fn string(&self, key: &str) -> Option<&str> {
        match self.metadata.get(key) {
            Some(Value::Str(s)) => Some(s),
            _ => None,
        }
    }

    /// The tensor of this name.
    pub fn tensor(&self, name: &str) -> Option<&TensorInfo> {
        self.tensors.iter().find(|t| t.name == name)
    }

    /// What the llama architecture needs: dimensions that are positive and divide as they must,
    /// the vocabulary's arrays of one length, and the main tensors of the shapes they imply.
    fn check_model(&self) -> Result<(), GgufError> {
        let kind = self.string("general.type").unwrap_or("model");
        let arch = self.string("general.architecture").ok_or_else(|| bad("general.architecture is missing"))?;
        if arch != "llama" {
            return Err(bad(format!("architecture `{arch}`; only `llama` models (and their adapters) are read")));
        }
        if kind == "adapter" {
            return self.check_adapter();
        }
        let n_embd = self.positive("llama.embedding_length")?;
        let n_head = self.positive("llama.attention.head_count")?;
        let n_head_kv =
            self.metadata.get("llama.attention.head_count_kv").map_or(Ok(n_head), |_| self.positive("llama.attention.head_count_kv"))?;
        let n_layer = self.positive("llama.block_count")?;
        self.positive("llama.context_length")?;
        self.positive("llama.feed_forward_length")?;
        if n_embd % n_head != 0 || n_head % n_head_kv != 0 {
            return Err(bad(format!("{n_head} heads over {n_head_kv} key-value heads and {n_embd} channels do not divide evenly")));
        }
        if n_layer > 1024 {
            return Err(bad(format!("llama.block_count is {n_layer}")));
        }
        let tokens = match self.metadata.get("tokenizer.ggml.tokens") {
            Some(Value::Array(t)) if !t.is_empty() => t.len(),
            _ => return Err(bad("tokenizer.ggml.tokens is missing or empty")),
        };
        for key in ["tokenizer.ggml.token_type", "tokenizer.ggml.scores"] {
            if let Some(v) = self.metadata.get(key) {
                match v {
                    Value::Array(a) if a.len() == tokens => {}
                    Value::Array(a) => return Err(bad(format!("{key} has {} entries for {tokens} tokens", a.len()))),
                    _ => return Err(bad(format!("{key} is not an array"))),
                }
            }
        }
        for key in [
            "tokenizer.ggml.bos_token_id",
            "tokenizer.ggml.eos_token_id",
            "tokenizer.ggml.padding_token_id",
            "tokenizer.ggml.unknown_token_id",
        ] {
            if let Some(v) = self.metadata.get(key) {
                match v.as_int() {
                    Some(id) if id >= 0 && (id as usize) < tokens => {}
                    _ => return Err(bad(format!("{key} is {v:?}, not a token of the {tokens}"))),
                }
            }
        }
        let embd = self.tensor("token_embd.weight").ok_or_else(|| bad("the tensor token_embd.weight is missing"))?;
        if embd.dims.first() != Some(&n_embd) || embd.dims.get(1).copied() != Some(tokens as u64) {
            return Err(bad(format!("token_embd.weight is {:?}, not [{n_embd}, {tokens}]", embd.dims)));
        }
        for layer in 0..n_layer {
            let q = self
                .tensor(&format!("blk.{layer}.attn_q.weight"))
                .ok_or_else(|| bad(format!("the tensor blk.{layer}.attn_q.weight is missing")))?;
            if q.dims != [n_embd, n_embd] {
                return Err(bad(format!("blk.{layer}.attn_q.weight is {:?}, not [{n_embd}, {n_embd}]", q.dims)));
            }
        }
        Ok(())
    }

    /// A LoRA adapter: every tensor a `.lora_a`/`.lora_b` pair of one rank.
    fn check_adapter(&self) -> Result<(), GgufError> {
        if self.string("adapter.type") != Some("lora") {
            return Err(bad("an adapter whose adapter.type is not `lora`"));
        }
        match self.metadata.get("adapter.lora.alpha") {
            Some(Value::Float(a)) if a.is_finite() && *a > 0.0 => {}
            v => return Err(bad(format!("adapter.lora.alpha is {v:?}: it must be a positive number"))),
        }
        if self.tensors.is_empty() {
            return Err(bad("an adapter with no tensors"));
        }
        for t in &self.tensors {
            if !(t.name.ends_with(".lora_a") || t.name.ends_with(".lora_b")) || t.dims.len() != 2 {
                return Err(bad(format!("adapter tensor {} ({:?}) is not a 2-D .lora_a or .lora_b", t.name, t.dims)));
            }
            if t.name.ends_with(".lora_a") {
                let b = t.name.replace(".lora_a", ".lora_b");
                let b = self.tensor(&b).ok_or_else(|| bad(format!("{} has no {b}", t.name)))?;
                if t.dims[1] != b.dims[0] {
                    return Err(bad(format!("{} is {:?} and its pair {:?}: the ranks differ", t.name, t.dims, b.dims)));
                }
            }
        }
        Ok(())
    }

    /// Checks that every tensor the adapter targets is in `model`, with the shape its
    /// `.lora_a`/`.lora_b` pair implies, so that an adapter for another base is refused before
    /// llama.cpp sees it.
    pub fn check_adapter_fits(&self, model: &GgufFile) -> Result<(), GgufError> {
        for a in self.tensors.iter().filter(|t| t.name.ends_with(".lora_a")) {
            let base = a.name.trim_end_matches(".lora_a");
            let b = self.tensor(&format!("{base}.lora_b")).expect("checked pairs");
            let w = model
                .tensor(base)
                .ok_or_else(|| bad(format!("it adapts {base}, which the model does not have: an adapter for another model?")))?;
            if w.dims.len() != 2 || w.dims[0] != a.dims[0] || w.dims[1] != b.dims[1] {
                return Err(bad(format!(
                    "it adapts {base} as [{}, {}], but the model's is {:?}: an adapter for another model?",
                    a.dims[0], b.dims[1], w.dims
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A GGUF writer for tests: metadata of (key, type, bytes) and tensors of (name, dims, type).
    pub(crate) fn write(path: &Path, kv: &[(&str, u32, Vec<u8>)], tensors: &[(&str, Vec<u64>, u32)], alignment: u64) {
        let mut out = b"GGUF".to_vec();
        out.extend(3u32.to_le_bytes());
        out.extend((tensors.len() as u64).to_le_bytes());
        out.extend((kv.len() as u64).to_le_bytes());
        let s = |out: &mut Vec<u8>, t: &str| {
            out.extend((t.len() as u64).to_le_bytes());
            out.extend(t.as_bytes());
        };
        for (k, ty, v) in kv {
            s(&mut out, k);
            out.extend(ty.to_le_bytes());
            out.extend(v);
        }
        let mut offset = 0u64;
        let mut sizes = Vec::new();
        for (name, dims, ty) in tensors {
            s(&mut out, name);
            out.extend((dims.len() as u32).to_le_bytes());
            for d in dims {
                out.extend(d.to_le_bytes());
            }
            out.extend(ty.to_le_bytes());
            out.extend(offset.to_le_bytes());
            let (block, bytes) = type_layout(*ty).unwrap();
            let size = dims.iter().product::<u64>() / block * bytes;
            sizes.push(size);
            offset += size.div_ceil(alignment) * alignment;
        }
        while !(out.len() as u64).is_multiple_of(alignment) {
            out.push(0);
        }
        out.extend(vec![0u8; offset as usize]);
        std::fs::write(path, out).unwrap();
    }

    fn u32v(v: u32) -> Vec<u8> {
        v.to_le_bytes().to_vec()
    }

    fn sv(t: &str) -> Vec<u8> {
        let mut v = (t.len() as u64).to_le_bytes().to_vec();
        v.extend(t.as_bytes());
        v
    }

    fn strings(items: &[&str]) -> Vec<u8> {
        let mut v = 8u32.to_le_bytes().to_vec();
        v.extend((items.len() as u64).to_le_bytes());
        for i in items {
            v.extend(sv(i));
        }
        v
    }

    /// A tiny llama: 2 layers, 64 channels, 4 heads, 3 tokens, with `tweak` applied to its metadata.
    fn tiny(path: &Path, tweak: impl FnOnce(&mut Vec<(&'static str, u32, Vec<u8>)>)) {
        let mut kv: Vec<(&str, u32, Vec<u8>)> = vec![
            ("general.architecture", 8, sv("llama")),
            ("llama.embedding_length", 4, u32v(64)),
            ("llama.attention.head_count", 4, u32v(4)),
            ("llama.attention.head_count_kv", 4, u32v(2)),
            ("llama.block_count", 4, u32v(2)),
            ("llama.context_length", 4, u32v(128)),
            ("llama.feed_forward_length", 4, u32v(128)),
            ("tokenizer.ggml.tokens", 9, strings(&["a", "b", "c"])),
        ];
        tweak(&mut kv);
        let tensors =
            vec![("token_embd.weight", vec![64, 3], 0), ("blk.0.attn_q.weight", vec![64, 64], 3), ("blk.1.attn_q.weight", vec![64, 64], 3)];
        write(path, &kv, &tensors, 32);
    }

    #[test]
    fn a_well_formed_file_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.gguf");
        tiny(&p, |_| {});
        let f = GgufFile::read(&p).unwrap();
        assert_eq!(f.tensors.len(), 3);
        assert_eq!(f.string("general.architecture"), Some("llama"));
        assert_eq!(f.tensor("blk.0.attn_q.weight").unwrap().bytes, 64 * 64 / 32 * 20);
    }

    #[test]
    fn what_would_crash_llama_cpp_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.gguf");
        type Tweak = Box<dyn FnOnce(&mut Vec<(&'static str, u32, Vec<u8>)>)>;
        let cases: Vec<(Tweak, &str)> = vec![
            (Box::new(|kv| kv.push(("general.alignment", 4, u32v(0)))), "alignment"),
            (Box::new(|kv| kv[2] = ("llama.attention.head_count", 4, u32v(0))), "must be positive"),
            (Box::new(|kv| kv[2] = ("llama.attention.head_count", 4, u32v(3))), "divide evenly"),
            (
                Box::new(|kv| {
                    let mut v = 5u32.to_le_bytes().to_vec();
                    v.extend(4u64.to_le_bytes());
                    v.extend([1u8; 16]);
                    kv.push(("tokenizer.ggml.token_type", 9, v))
                }),
                "4 entries for 3 tokens",
            ),
            (Box::new(|kv| kv.push(("tokenizer.ggml.eos_token_id", 4, u32v(7)))), "not a token"),
            (Box::new(|kv| kv[0] = ("general.architecture", 8, sv("gpt2"))), "architecture `gpt2`"),
        ];
        for (tweak, want) in cases {
            tiny(&p, tweak);
            let e = GgufFile::read(&p).unwrap_err().to_string();
            assert!(e.contains(want), "{want}: {e}");
        }
        std::fs::write(&p, b"GGML").unwrap();
        assert!(GgufFile::read(&p).unwrap_err().to_string().contains("not a GGUF"));
        // A huge array count in a tiny file is refused before anything is allocated.
        let mut head = b"GGUF".to_vec();
        head.extend(3u32.to_le_bytes());
        head.extend(0u64.to_le_bytes());
        head.extend(1u64.to_le_bytes());
        head.extend(sv("x"));
        head.extend(9u32.to_le_bytes());
        head.extend(0u32.to_le_bytes());
        head.extend(u64::MAX.to_le_bytes());
        std::fs::write(&p, head).unwrap();
        assert!(GgufFile::read(&p).unwrap_err().to_string().contains("does not fit"));
    }

    #[test]
    fn truncated_tensor_data_are_found() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.gguf");
        tiny(&p, |_| {});
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 100]).unwrap();
        assert!(GgufFile::read(&p).unwrap_err().to_string().contains("past the end"));
    }

    proptest::proptest! {
        /// Any byte flipped, any truncation of a well-formed file: an error or a file, never a
        /// panic, and nothing allocated beyond the file's own size (counts are checked against
        /// the bytes left before anything is reserved).
        #[test]
        fn mutated_files_are_errors_not_panics(flips in proptest::collection::vec((0usize..2048, proptest::num::u8::ANY), 1..8), cut in proptest::option::of(0usize..2048)) {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("m.gguf");
            tiny(&p, |_| {});
            let mut bytes = std::fs::read(&p).unwrap();
            for (at, b) in flips {
                let n = bytes.len();
                bytes[at % n] = b;
            }
            if let Some(c) = cut {
                bytes.truncate(c.min(bytes.len()));
            }
            std::fs::write(&p, &bytes).unwrap();
            if let Ok(f) = GgufFile::read(&p) {
                let total: u64 = f.tensors.iter().map(|t| t.bytes).sum();
                proptest::prop_assert!(total <= bytes.len() as u64);
            }
        }
    }
}
