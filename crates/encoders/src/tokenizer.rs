//! The CLIP byte-level BPE tokenizer (OpenAI `simple_tokenizer.py`), context 77. The vocabulary
//! (`bpe_simple_vocab_16e6.txt`, MIT, OpenAI) is bundled by the `instant-clip-tokenizer` crate;
//! nothing is downloaded. Text is lower-cased; unlike OpenAI's version there is no `ftfy` repair
//! and no HTML unescaping (irrelevant for plain ASCII instructions; `docs/encoders.md`).

/// Start-of-text id.
pub const SOT: u32 = 49406;
/// End-of-text id (the largest id; the pooled row).
pub const EOT: u32 = 49407;

/// CLIP tokenizer with a fixed context.
pub struct ClipTokenizer {
    inner: instant_clip_tokenizer::Tokenizer,
    context: usize,
}

impl std::fmt::Debug for ClipTokenizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClipTokenizer").field("context", &self.context).finish()
    }
}

impl Default for ClipTokenizer {
    fn default() -> Self {
        Self::new(77)
    }
}

impl ClipTokenizer {
    /// Loads the bundled vocabulary (about 50 ms). `context` is clamped to at least 3.
    pub fn new(context: usize) -> Self {
        ClipTokenizer { inner: instant_clip_tokenizer::Tokenizer::new(), context: context.max(3) }
    }

    /// Context length.
    pub fn context(&self) -> usize {
        self.context
    }

    /// `SOT, tokens…, EOT`, without padding; truncated to the context keeping EOT last (as
    /// OpenAI's `clip.tokenize(truncate=True)`).
    pub fn encode(&self, text: &str) -> Vec<u32> {
        let mut toks = vec![self.inner.start_of_text()];
        self.inner.encode(text, &mut toks);
        toks.truncate(self.context - 1);
        toks.push(self.inner.end_of_text());
        toks.into_iter().map(|t| u32::from(t.to_u16())).collect()
    }

    /// Encodes and pads with 0 to the context (OpenAI `clip.tokenize`); padding does not change
    /// the pooled feature because the mask is causal.
    pub fn encode_padded(&self, text: &str) -> Vec<u32> {
        let mut ids = self.encode(text);
        ids.resize(self.context, 0);
        ids
    }

    /// A batch padded with 0 to the longest sequence of the batch (not to 77: the EOT rows are the
    /// same and the forward is cheaper).
    pub fn encode_batch(&self, texts: &[&str]) -> Vec<Vec<u32>> {
        let mut rows: Vec<Vec<u32>> = texts.iter().map(|t| self.encode(t)).collect();
        let l = rows.iter().map(Vec::len).max().unwrap_or(0);
        for r in &mut rows {
            r.resize(l, 0);
        }
        rows
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_ids_truncation_and_padding() {
        let t = ClipTokenizer::new(77);
        assert_eq!(t.encode("a photo of a cat"), vec![SOT, 320, 1125, 539, 320, 2368, EOT]);
        let long = "hand ".repeat(200);
        let ids = t.encode(&long);
        assert_eq!(ids.len(), 77);
        assert_eq!((ids[0], ids[76]), (SOT, EOT));
        let b = t.encode_batch(&["a cat", "a photo of a cat"]);
        assert_eq!(b[0], vec![SOT, 320, 2368, EOT, 0, 0, 0]);
        assert_eq!(t.encode_padded("a cat").len(), 77);
    }
}
