//! Checkpoints: the full solver state ([`State`]) plus an opaque blob the stepper adds
//! (its counters, the history so far), so that a restarted run continues bit for bit.
//!
//! File layout (all integers little-endian):
//! ```text
//! offset  size  content
//! 0       8     magic "FPICCKPT"
//! 8       4     format version (u32, currently 1)
//! 12      4     reserved (0)
//! 16      8     payload length L (u64)
//! 24      L     payload
//! 24+L    8     CRC-64/XZ of bytes 0 .. 24+L
//! ```
//! The payload stores every f64 as its IEEE-754 bit pattern, so a round trip is exact.
//! Materials (serde) go through `serde_json::Value` encoded in binary here — never via
//! decimal text — so their numbers are exact too.
//!
//! Written with io::atomic (temporary file, fsync, rename): the previous checkpoint stays
//! intact until the new one is complete on disk.

use crate::grid::{Boundary, Grid};
use crate::io::atomic;
use crate::io::results::History;
use crate::material::Material;
use crate::particles::{DamageFields, Particles, StrengthFields};
use crate::solver::stage::State;
use serde_json::Value;
use std::path::Path;

const MAGIC: &[u8; 8] = b"FPICCKPT";
const VERSION: u32 = 1;
const HEADER: usize = 24;

/// Write `state` and `extra` to `path` atomically.
pub fn write_checkpoint(path: &Path, state: &State, extra: &[u8]) -> Result<(), String> {
    let bytes = encode(state, extra)?;
    atomic::write(path, &bytes).map_err(|e| format!("cannot write checkpoint {}: {e}", path.display()))?;
    // make the rename itself durable
    if let Some(dir) = path.parent() {
        let dir = if dir.as_os_str().is_empty() { Path::new(".") } else { dir };
        if let Ok(d) = std::fs::File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Read a checkpoint; refuses files that are truncated, corrupted or of another version.
pub fn read_checkpoint(path: &Path) -> Result<(State, Vec<u8>), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read checkpoint {}: {e}", path.display()))?;
    decode(&bytes).map_err(|e| format!("checkpoint {} refused: {e}", path.display()))
}

/// The checkpoint file content for `state` and `extra`.
pub fn encode(state: &State, extra: &[u8]) -> Result<Vec<u8>, String> {
    let mut w = Writer::default();
    put_grid(&mut w, &state.grid);
    // materials: serde value tree, verified to come back equal (fails e.g. on NaN)
    let v = serde_json::to_value(&state.materials).map_err(|e| format!("materials: {e}"))?;
    let back: Vec<Material> = serde_json::from_value(v.clone()).map_err(|e| format!("materials: {e}"))?;
    if back != state.materials {
        return Err("materials cannot be stored exactly (a NaN or infinite property?)".into());
    }
    put_value(&mut w, &v);
    put_particles(&mut w, &state.particles);
    w.f64(state.time);
    w.u64(state.step);
    w.u64(state.pulse as u64);
    w.f64(state.deposited_energy);
    w.f64(state.escaped_energy);
    match &state.deposited_per_cell {
        Some(d) => {
            w.u8(1);
            w.f64s(d);
        }
        None => w.u8(0),
    }
    w.f64(state.boundary_energy_loss);
    w.bytes(extra);

    let payload = w.0;
    let mut out = Vec::with_capacity(HEADER + payload.len() + 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&payload);
    let crc = crc64(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(out)
}

/// Parse checkpoint bytes.
pub fn decode(bytes: &[u8]) -> Result<(State, Vec<u8>), String> {
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err("not an fpic checkpoint (wrong magic bytes)".into());
    }
    if bytes.len() < HEADER + 8 {
        return Err(format!("truncated: {} bytes, shorter than the header", bytes.len()));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    if version != VERSION {
        return Err(format!("format version {version}, this fpic reads version {VERSION}"));
    }
    let len = u64::from_le_bytes(bytes[16..24].try_into().unwrap());
    let expected = (HEADER as u64).checked_add(len).and_then(|v| v.checked_add(8));
    if expected != Some(bytes.len() as u64) {
        return Err(match expected {
            Some(e) if e > bytes.len() as u64 => {
                format!("truncated: {} bytes, the header announces {e} (the write was interrupted?)", bytes.len())
            }
            Some(e) => format!("{} bytes, the header announces {e} (trailing data or corrupted header)", bytes.len()),
            None => "corrupted header (impossible payload length)".into(),
        });
    }
    let body = &bytes[..bytes.len() - 8];
    let stored = u64::from_le_bytes(bytes[bytes.len() - 8..].try_into().unwrap());
    let crc = crc64(body);
    if crc != stored {
        return Err(format!("corrupted: checksum mismatch (stored {stored:016x}, computed {crc:016x})"));
    }
    let mut r = Reader::new(&body[HEADER..]);
    let grid = get_grid(&mut r)?;
    let v = get_value(&mut r, 0)?;
    let materials: Vec<Material> = serde_json::from_value(v).map_err(|e| format!("materials: {e}"))?;
    let particles = get_particles(&mut r)?;
    let time = r.f64()?;
    let step = r.u64()?;
    let pulse = r.u64()? as usize;
    let deposited_energy = r.f64()?;
    let escaped_energy = r.f64()?;
    let deposited_per_cell = if r.u8()? == 1 { Some(r.f64s()?) } else { None };
    let boundary_energy_loss = r.f64()?;
    let extra = r.bytes()?.to_vec();
    if r.pos != r.b.len() {
        return Err(format!("{} unread bytes after the state", r.b.len() - r.pos));
    }
    let state = State {
        grid,
        materials,
        particles,
        time,
        step,
        pulse,
        deposited_energy,
        escaped_energy,
        deposited_per_cell,
        boundary_energy_loss,
    };
    Ok((state, extra))
}

// ---------------------------------------------------------------------------------------
// CRC-64/XZ (polynomial 0x42F0E1EBA9EA3693 of ECMA-182, reflected, init and xorout all
// ones); check value for "123456789" is 0x995DC9BBDF1939FA (Greg Cook's CRC catalogue).

const fn crc_table() -> [u64; 256] {
    let poly: u64 = 0xC96C_5795_D787_0F42; // reflected
    let mut t = [0u64; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u64;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 == 1 { (c >> 1) ^ poly } else { c >> 1 };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}
static CRC_TABLE: [u64; 256] = crc_table();

/// CRC-64/XZ of `data`.
pub fn crc64(data: &[u8]) -> u64 {
    let mut c = !0u64;
    for &b in data {
        c = CRC_TABLE[((c ^ b as u64) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

// ---------------------------------------------------------------------------------------
// binary writer / reader

/// Little-endian binary writer with exact f64 (bit patterns); the stepper can use it to
/// build the `extra` blob of a checkpoint (its counters, the history so far).
#[derive(Default)]
pub struct Writer(pub Vec<u8>);
impl Writer {
    pub fn new() -> Self {
        Self::default()
    }
    /// The bytes written so far.
    pub fn into_bytes(self) -> Vec<u8> {
        self.0
    }
    pub fn u8(&mut self, v: u8) {
        self.0.push(v)
    }
    pub fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes())
    }
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits())
    }
    pub fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        for x in v {
            self.f64(*x);
        }
    }
    pub fn u16s(&mut self, v: &[u16]) {
        self.u64(v.len() as u64);
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    pub fn bytes(&mut self, v: &[u8]) {
        self.u64(v.len() as u64);
        self.0.extend_from_slice(v);
    }
    pub fn str(&mut self, s: &str) {
        self.bytes(s.as_bytes())
    }
    /// A [`History`] (column names and rows), for [`Reader::history`].
    pub fn history(&mut self, h: &History) {
        self.u64(h.columns.len() as u64);
        for c in &h.columns {
            self.str(c);
        }
        self.u64(h.rows.len() as u64);
        for r in &h.rows {
            self.f64s(r);
        }
    }
}

/// Reader for what [`Writer`] wrote; every read is bounds-checked (errors, no panics).
pub struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
}
impl<'a> Reader<'a> {
    pub fn new(b: &'a [u8]) -> Self {
        Reader { b, pos: 0 }
    }
    /// True when every byte has been read.
    pub fn is_at_end(&self) -> bool {
        self.pos == self.b.len()
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if n > self.b.len() - self.pos {
            return Err(format!("payload ends early at byte {} (needs {n} more)", self.pos));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    pub fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    pub fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    pub fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_bits(self.u64()?))
    }
    /// A length prefix for items of `size` bytes, checked against what is left.
    fn len(&mut self, size: usize) -> Result<usize, String> {
        let n = self.u64()?;
        if n > ((self.b.len() - self.pos) / size.max(1)) as u64 {
            return Err(format!("length {n} at byte {} exceeds the payload", self.pos - 8));
        }
        Ok(n as usize)
    }
    pub fn f64s(&mut self) -> Result<Vec<f64>, String> {
        let n = self.len(8)?;
        Ok(self.take(n * 8)?.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn u16s(&mut self) -> Result<Vec<u16>, String> {
        let n = self.len(2)?;
        Ok(self.take(n * 2)?.chunks_exact(2).map(|c| u16::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.len(1)?;
        self.take(n)
    }
    pub fn str(&mut self) -> Result<String, String> {
        String::from_utf8(self.bytes()?.to_vec()).map_err(|e| format!("invalid UTF-8: {e}"))
    }
    /// A [`History`] written by [`Writer::history`].
    pub fn history(&mut self) -> Result<History, String> {
        let nc = self.len(8)?;
        let columns = (0..nc).map(|_| self.str()).collect::<Result<Vec<_>, _>>()?;
        let nr = self.len(8)?;
        let rows = (0..nr).map(|_| self.f64s()).collect::<Result<Vec<_>, _>>()?;
        Ok(History { columns, rows })
    }
}

fn put_grid(w: &mut Writer, g: &Grid) {
    for v in g.origin.iter().chain(&g.dx) {
        w.f64(*v);
    }
    for n in g.n {
        w.u64(n as u64);
    }
    for b in g.boundary {
        w.u8(match b {
            Boundary::Free => 0,
            Boundary::Wall => 1,
            Boundary::Periodic => 2,
            Boundary::Outflow => 3,
        });
    }
}
fn get_grid(r: &mut Reader) -> Result<Grid, String> {
    let mut f = [0.0; 6];
    for v in &mut f {
        *v = r.f64()?;
    }
    let mut n = [0usize; 3];
    for v in &mut n {
        *v = r.u64()? as usize;
    }
    let mut boundary = [Boundary::Free; 3];
    for b in &mut boundary {
        *b = match r.u8()? {
            0 => Boundary::Free,
            1 => Boundary::Wall,
            2 => Boundary::Periodic,
            3 => Boundary::Outflow,
            x => return Err(format!("unknown boundary code {x}")),
        };
    }
    Ok(Grid { origin: [f[0], f[1], f[2]], dx: [f[3], f[4], f[5]], n, boundary, first: [0; 3] })
}

fn put_particles(w: &mut Writer, p: &Particles) {
    w.u16s(&p.body);
    w.u16s(&p.material);
    for a in p.x.iter().chain(&p.h) {
        w.f64s(a);
    }
    for a in [&p.mass, &p.rho, &p.e, &p.p, &p.c] {
        w.f64s(a);
    }
    for a in &p.u {
        w.f64s(a);
    }
    w.f64s(&p.temperature);
    match &p.strength {
        Some(s) => {
            w.u8(1);
            for a in &s.s {
                w.f64s(a);
            }
            w.f64s(&s.eps_p);
        }
        None => w.u8(0),
    }
    match &p.damage {
        Some(d) => {
            w.u8(1);
            w.f64s(&d.vp);
            w.f64s(&d.sigma_max);
            w.bytes(&d.fractured);
        }
        None => w.u8(0),
    }
}
fn get_particles(r: &mut Reader) -> Result<Particles, String> {
    let body = r.u16s()?;
    let material = r.u16s()?;
    let x = [r.f64s()?, r.f64s()?, r.f64s()?];
    let h = [r.f64s()?, r.f64s()?, r.f64s()?];
    let mass = r.f64s()?;
    let rho = r.f64s()?;
    let e = r.f64s()?;
    let p = r.f64s()?;
    let c = r.f64s()?;
    let u = [r.f64s()?, r.f64s()?, r.f64s()?];
    let temperature = r.f64s()?;
    let strength = match r.u8()? {
        0 => None,
        1 => Some(StrengthFields {
            s: [r.f64s()?, r.f64s()?, r.f64s()?, r.f64s()?, r.f64s()?, r.f64s()?],
            eps_p: r.f64s()?,
        }),
        x => return Err(format!("bad strength flag {x}")),
    };
    let damage = match r.u8()? {
        0 => None,
        1 => Some(DamageFields { vp: r.f64s()?, sigma_max: r.f64s()?, fractured: r.bytes()?.to_vec() }),
        x => return Err(format!("bad damage flag {x}")),
    };
    Ok(Particles { body, material, x, h, mass, rho, e, p, c, u, temperature, strength, damage })
}

/// serde_json value tree in binary (numbers keep their exact representation).
fn put_value(w: &mut Writer, v: &Value) {
    match v {
        Value::Null => w.u8(0),
        Value::Bool(false) => w.u8(1),
        Value::Bool(true) => w.u8(2),
        Value::Number(n) => {
            if let Some(u) = n.as_u64() {
                w.u8(3);
                w.u64(u);
            } else if let Some(i) = n.as_i64() {
                w.u8(4);
                w.u64(i as u64);
            } else {
                w.u8(5);
                w.f64(n.as_f64().unwrap_or(f64::NAN));
            }
        }
        Value::String(s) => {
            w.u8(6);
            w.str(s);
        }
        Value::Array(a) => {
            w.u8(7);
            w.u64(a.len() as u64);
            for x in a {
                put_value(w, x);
            }
        }
        Value::Object(o) => {
            w.u8(8);
            w.u64(o.len() as u64);
            for (k, x) in o {
                w.str(k);
                put_value(w, x);
            }
        }
    }
}
fn get_value(r: &mut Reader, depth: usize) -> Result<Value, String> {
    if depth > 64 {
        return Err("material data nested too deeply".into());
    }
    Ok(match r.u8()? {
        0 => Value::Null,
        1 => Value::Bool(false),
        2 => Value::Bool(true),
        3 => Value::from(r.u64()?),
        4 => Value::from(r.u64()? as i64),
        5 => {
            let f = r.f64()?;
            Value::Number(serde_json::Number::from_f64(f).ok_or("non-finite number in material data")?)
        }
        6 => Value::String(r.str()?),
        7 => {
            let n = r.len(1)?;
            let mut a = Vec::with_capacity(n);
            for _ in 0..n {
                a.push(get_value(r, depth + 1)?);
            }
            Value::Array(a)
        }
        8 => {
            let n = r.len(1)?;
            let mut o = serde_json::Map::new();
            for _ in 0..n {
                let k = r.str()?;
                o.insert(k, get_value(r, depth + 1)?);
            }
            Value::Object(o)
        }
        t => return Err(format!("bad value tag {t} in material data")),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn crc64_check_value() {
        assert_eq!(crc64(b"123456789"), 0x995D_C9BB_DF19_39FA);
    }
}
