//! CLIP's byte-level BPE tokenizer, reading the `vocab.json` + `merges.txt` of a CLIP folder.
//!
//! The steps follow the `transformers` CLIP tokenizers (`CLIPTokenizerFast`):
//! 1. clean: Unicode NFC, every whitespace run becomes one space, lower case;
//! 2. pre-tokenise with CLIP's pattern: the two special tokens, the English contractions
//!    `'s 't 're 've 'm 'll 'd`, runs of letters, single digits, runs of other non-space
//!    characters (whitespace separates pieces and is dropped);
//! 3. map each piece's UTF-8 bytes to the printable characters of GPT-2's byte table, mark the
//!    last character with `</w>` and apply the merges, lowest rank first;
//! 4. look the pieces up in the vocabulary, add `<|startoftext|>` and `<|endoftext|>`, and keep
//!    at most `context_length` tokens (the end token always survives truncation).
//!
//! Not done (like `transformers` without the optional `ftfy` package): ftfy's repair of mojibake
//! and HTML-entity unescaping of OpenAI's original code.

use anyhow::{bail, ensure, Context, Result};
use regex::Regex;
use std::collections::HashMap;
use std::path::Path;
use unicode_normalization::UnicodeNormalization;

/// First token of every sequence.
pub const START_TOKEN: &str = "<|startoftext|>";
/// Last token of every sequence; its features are the text's features.
pub const END_TOKEN: &str = "<|endoftext|>";
/// Marks the last symbol of a word.
pub const END_OF_WORD: &str = "</w>";
/// CLIP's context length (`max_position_embeddings` of every released CLIP text model).
pub const CLIP_CONTEXT_LENGTH: usize = 77;

/// CLIP's pre-tokenisation pattern (applied to cleaned, lower-cased text).
const PIECE_PATTERN: &str = r"<\|startoftext\|>|<\|endoftext\|>|'s|'t|'re|'ve|'m|'ll|'d|\p{L}+|\p{N}|[^\s\p{L}\p{N}]+";

/// Vocabulary, merge ranks and the byte table of one CLIP folder.
pub struct ClipTokenizer {
    vocab: HashMap<String, u32>,
    ranks: HashMap<(String, String), usize>,
    byte_chars: [char; 256],
    pattern: Regex,
    start_id: u32,
    end_id: u32,
    context_length: usize,
}

/// GPT-2's reversible map from bytes to printable characters: printable Latin-1 bytes stand for
/// themselves, the other 68 bytes take the characters from U+0100 on, in byte order.
pub fn byte_chars() -> [char; 256] {
    let mut table = ['\0'; 256];
    let mut next = 256u32;
    for (b, slot) in table.iter_mut().enumerate() {
        let printable = (0x21..=0x7E).contains(&b) || (0xA1..=0xAC).contains(&b) || (0xAE..=0xFF).contains(&b);
        *slot = if printable {
            char::from(b as u8)
        } else {
            next += 1;
            char::from_u32(next - 1).expect("U+0100..U+0143 are characters")
        };
    }
    table
}

/// Text as the tokenizer sees it: NFC, whitespace runs collapsed to one space, trimmed, lower case.
pub fn clean_text(text: &str) -> String {
    let nfc: String = text.nfc().collect();
    nfc.split_whitespace().collect::<Vec<_>>().join(" ").to_lowercase()
}

impl ClipTokenizer {
    /// Reads `vocab.json` and `merges.txt` from a CLIP folder.
    pub fn from_folder(dir: &Path, context_length: usize) -> Result<ClipTokenizer> {
        let vocab_path = dir.join("vocab.json");
        let merges_path = dir.join("merges.txt");
        let vocab_text = std::fs::read_to_string(&vocab_path)
            .with_context(|| format!("cannot read {} (a CLIP folder has vocab.json and merges.txt)", vocab_path.display()))?;
        let vocab: HashMap<String, u32> =
            serde_json::from_str(&vocab_text).with_context(|| format!("{} is not a JSON object of token → id", vocab_path.display()))?;
        let merges_text = std::fs::read_to_string(&merges_path).with_context(|| format!("cannot read {}", merges_path.display()))?;
        let merges = parse_merges(&merges_text).with_context(|| format!("in {}", merges_path.display()))?;
        ClipTokenizer::new(vocab, merges, context_length).with_context(|| format!("CLIP tokenizer files in {}", dir.display()))
    }

    /// A tokenizer from a vocabulary and merges in rank order. Checks that the vocabulary has the
    /// two special tokens, every byte symbol with and without `</w>` (so any text tokenises), and
    /// the result of every merge.
    pub fn new(vocab: HashMap<String, u32>, merges: Vec<(String, String)>, context_length: usize) -> Result<ClipTokenizer> {
        ensure!(context_length >= 2, "context length {context_length} leaves no room for the start and end tokens");
        let id_of = |t: &str| vocab.get(t).copied().with_context(|| format!("the vocabulary has no {t:?} token"));
        let (start_id, end_id) = (id_of(START_TOKEN)?, id_of(END_TOKEN)?);
        let byte_chars = byte_chars();
        let missing: Vec<String> = byte_chars
            .iter()
            .flat_map(|c| [c.to_string(), format!("{c}{END_OF_WORD}")])
            .filter(|s| !vocab.contains_key(s))
            .collect();
        ensure!(
            missing.is_empty(),
            "the vocabulary lacks {} of the 512 byte-level base symbols (e.g. {:?}); is this a CLIP vocab.json?",
            missing.len(),
            &missing[..missing.len().min(3)]
        );
        let mut ranks = HashMap::with_capacity(merges.len());
        for (rank, (a, b)) in merges.into_iter().enumerate() {
            let merged = format!("{a}{b}");
            ensure!(vocab.contains_key(&merged), "merge {} `{a} {b}` makes {merged:?}, which is not in the vocabulary", rank + 1);
            ranks.entry((a, b)).or_insert(rank);
        }
        let pattern = Regex::new(PIECE_PATTERN).expect("the CLIP pattern is a valid regex");
        Ok(ClipTokenizer { vocab, ranks, byte_chars, pattern, start_id, end_id, context_length })
    }

    pub fn start_id(&self) -> u32 {
        self.start_id
    }

    pub fn end_id(&self) -> u32 {
        self.end_id
    }

    pub fn context_length(&self) -> usize {
        self.context_length
    }

    /// Number of entries in the vocabulary.
    pub fn vocab_len(&self) -> usize {
        self.vocab.len()
    }

    /// Largest token id (the embedding table must have a row for it).
    pub fn max_id(&self) -> u32 {
        self.vocab.values().copied().max().unwrap_or(0)
    }

    /// Token ids of `text`: start token, the BPE tokens, end token, truncated to the context
    /// length by dropping text tokens from the end (the end token is kept). No padding.
    pub fn encode(&self, text: &str) -> Vec<u32> {
        let mut ids = vec![self.start_id];
        ids.extend(self.text_ids(text, self.context_length - 2));
        ids.push(self.end_id);
        ids
    }

    /// The first `limit` BPE token ids of `text` (no start/end tokens). Stops tokenising once it
    /// has them, so a huge prompt costs no more than its kept part.
    pub fn text_ids(&self, text: &str, limit: usize) -> Vec<u32> {
        let cleaned = clean_text(text);
        let mut ids = Vec::new();
        for piece in self.pattern.find_iter(&cleaned).map(|m| m.as_str()) {
            if ids.len() >= limit {
                break;
            }
            if piece == START_TOKEN || piece == END_TOKEN {
                ids.push(self.vocab[piece]);
                continue;
            }
            // Every symbol BPE can produce is in the vocabulary: `new` checked the base symbols
            // and every merge result.
            ids.extend(self.bpe(piece).iter().map(|s| self.vocab[s]));
        }
        ids.truncate(limit);
        ids
    }

    /// The pre-tokenised pieces of already cleaned text.
    pub fn pieces<'t>(&self, cleaned: &'t str) -> Vec<&'t str> {
        self.pattern.find_iter(cleaned).map(|m| m.as_str()).collect()
    }

    /// The BPE symbols of one piece (its bytes mapped through [`byte_chars`], `</w>` on the last).
    pub fn bpe(&self, piece: &str) -> Vec<String> {
        let mut symbols: Vec<String> = piece.bytes().map(|b| self.byte_chars[b as usize].to_string()).collect();
        match symbols.last_mut() {
            Some(last) => last.push_str(END_OF_WORD),
            None => return symbols,
        }
        while symbols.len() > 1 {
            let best = symbols
                .windows(2)
                .filter_map(|w| self.ranks.get(&(w[0].clone(), w[1].clone())).map(|&r| (r, (w[0].clone(), w[1].clone()))))
                .min_by_key(|(r, _)| *r);
            let Some((_, (a, b))) = best else { break };
            symbols = merge_pair(&symbols, &a, &b);
        }
        symbols
    }
}

/// Replaces every non-overlapping occurrence of the adjacent pair (a, b), left to right.
fn merge_pair(symbols: &[String], a: &str, b: &str) -> Vec<String> {
    let mut out = Vec::with_capacity(symbols.len());
    let mut i = 0;
    while i < symbols.len() {
        if i + 1 < symbols.len() && symbols[i] == a && symbols[i + 1] == b {
            out.push(format!("{a}{b}"));
            i += 2;
        } else {
            out.push(symbols[i].clone());
            i += 1;
        }
    }
    out
}

/// Merge pairs of a `merges.txt`, in rank order: one `left right` pair per line, after an
/// optional `#version` header.
pub fn parse_merges(text: &str) -> Result<Vec<(String, String)>> {
    let mut merges = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if (n == 0 && line.starts_with("#version")) || line.trim().is_empty() {
            continue;
        }
        let parts: Vec<&str> = line.split(' ').collect();
        if parts.len() != 2 || parts.iter().any(|p| p.is_empty()) {
            bail!("line {}: {line:?} is not a merge of two symbols separated by one space", n + 1);
        }
        merges.push((parts[0].to_string(), parts[1].to_string()));
    }
    Ok(merges)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small vocabulary of our own: the 512 base symbols, a few merges, the special tokens.
    fn small_tokenizer(context_length: usize) -> ClipTokenizer {
        let merges: Vec<(String, String)> = [("l", "i"), ("li", "f"), ("h", "e</w>"), ("t", "he</w>"), ("b", "o"), ("bo", "x</w>"), ("'", "s</w>")]
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        let mut tokens: Vec<String> = byte_chars().iter().map(|c| c.to_string()).collect();
        tokens.extend(byte_chars().iter().map(|c| format!("{c}{END_OF_WORD}")));
        tokens.extend(merges.iter().map(|(a, b)| format!("{a}{b}")));
        tokens.push(START_TOKEN.into());
        tokens.push(END_TOKEN.into());
        let vocab = tokens.into_iter().enumerate().map(|(i, t)| (t, i as u32)).collect();
        ClipTokenizer::new(vocab, merges, context_length).unwrap()
    }

    fn symbols(t: &ClipTokenizer, text: &str) -> Vec<String> {
        t.pieces(&clean_text(text)).iter().flat_map(|p| t.bpe(p)).collect()
    }

    #[test]
    fn byte_table_is_a_bijection_onto_printable_characters() {
        let table = byte_chars();
        let distinct: std::collections::HashSet<char> = table.iter().copied().collect();
        assert_eq!(distinct.len(), 256);
        assert_eq!(table[b'a' as usize], 'a');
        assert_eq!(table[b' ' as usize], 'Ġ', "space is the 33rd non-printable byte: U+0100 + 32");
        assert_eq!(table[0], 'Ā');
        assert!(table.iter().all(|c| !c.is_whitespace() && !c.is_control()));
    }

    #[test]
    fn cleaning_collapses_whitespace_lowercases_and_composes() {
        assert_eq!(clean_text("  Lift\tthe \n\n BOX  "), "lift the box");
        // "e" + combining acute (NFD) composes to "é" (NFC), then lower-cases.
        assert_eq!(clean_text("CAF\u{0045}\u{0301}"), "caf\u{00e9}");
    }

    #[test]
    fn merges_apply_by_rank_and_mark_word_ends() {
        let t = small_tokenizer(77);
        assert_eq!(symbols(&t, "lift the box"), ["lif", "t</w>", "the</w>", "box</w>"]);
        // Without a merge for "a b", a word stays in single bytes.
        assert_eq!(symbols(&t, "ab"), ["a", "b</w>"]);
        // Both occurrences of the best pair merge in one step.
        assert_eq!(symbols(&t, "lilif"), ["li", "li", "f</w>"]);
    }

    #[test]
    fn contractions_digits_and_punctuation_split_as_clip_does() {
        let t = small_tokenizer(77);
        assert_eq!(t.pieces(&clean_text("The box's 42 kg!?")), ["the", "box", "'s", "4", "2", "kg", "!?"]);
        assert_eq!(t.pieces("don't-stop"), ["don", "'t", "-", "stop"]);
        assert_eq!(symbols(&t, "box's"), ["box</w>", "'s</w>"]);
        assert_eq!(t.pieces("a<|endoftext|>b"), ["a", "<|endoftext|>", "b"]);
        let ids = t.encode("a<|endoftext|>");
        assert_eq!(ids[2], t.end_id(), "the literal special token maps to its id");
    }

    #[test]
    fn unicode_goes_through_utf8_bytes() {
        let t = small_tokenizer(77);
        // "é" is two UTF-8 bytes (C3 A9): two symbols, the second with the word end.
        assert_eq!(symbols(&t, "É"), ["Ã", "©</w>"]);
        // Letters of any script form one piece; the emoji is "other" and splits from the word.
        assert_eq!(t.pieces(&clean_text("Straße日本😀ok")), ["straße日本", "😀", "ok"]);
        let ids = t.encode("😀");
        assert_eq!(ids.len(), 2 + 4, "four UTF-8 bytes, no merges");
    }

    #[test]
    fn encode_adds_special_tokens_and_truncates_keeping_the_end() {
        let t = small_tokenizer(77);
        let ids = t.encode("the box");
        assert_eq!(ids, [t.start_id(), t.vocab["the</w>"], t.vocab["box</w>"], t.end_id()]);
        assert_eq!(t.encode(""), [t.start_id(), t.end_id()]);
        let long = "box ".repeat(100);
        let ids = t.encode(&long);
        assert_eq!(ids.len(), 77);
        assert_eq!(ids[0], t.start_id());
        assert_eq!(ids[76], t.end_id());
        assert!(ids[1..76].iter().all(|&i| i == t.vocab["box</w>"]));
        let short = small_tokenizer(5).encode(&long);
        assert_eq!(short, [t.start_id(), t.vocab["box</w>"], t.vocab["box</w>"], t.vocab["box</w>"], t.end_id()]);
    }

    #[test]
    fn bad_vocabularies_and_merges_are_clear_errors() {
        let err = ClipTokenizer::new(HashMap::new(), Vec::new(), 77).err().unwrap().to_string();
        assert!(err.contains("<|startoftext|>"), "{err}");
        let mut vocab: HashMap<String, u32> = [(START_TOKEN.to_string(), 0), (END_TOKEN.to_string(), 1)].into_iter().collect();
        vocab.insert("a".into(), 2);
        let err = ClipTokenizer::new(vocab, Vec::new(), 77).err().unwrap().to_string();
        assert!(err.contains("byte-level base symbols"), "{err}");
        let t = small_tokenizer(77);
        let err = ClipTokenizer::new(t.vocab.clone(), vec![("x".into(), "y".into())], 77).err().unwrap().to_string();
        assert!(err.contains("\"xy\", which is not in the vocabulary"), "{err}");
        assert!(parse_merges("#version: 0.2\nt h\nthe\n").is_err());
        assert_eq!(parse_merges("#version: 0.2\nt h\n\nth e</w>\n").unwrap().len(), 2);
    }
}
