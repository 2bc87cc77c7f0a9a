//! The built-in text encoder: a bag of words over the training prompts' vocabulary.
//!
//! A prompt becomes the L2-normalised vector of its word counts (lower-cased, split on anything
//! that is not a letter or a digit). The generator's learned projection of this vector is an
//! embedding bag (the mean of learned word vectors), trained with the generator. Words outside
//! the vocabulary are skipped and reported once each on stderr.

use super::TextEncoder;
use crate::gpu::Gpu;
use anyhow::{ensure, Context, Result};
use std::collections::{BTreeSet, HashMap, HashSet};

/// Bag-of-words encoder with a fixed vocabulary.
#[derive(Clone, Debug)]
pub struct BagOfWords {
    vocab: Vec<String>,
    index: HashMap<String, usize>,
    reported_unknown: HashSet<String>,
}

/// Lower-cased words of a prompt: maximal runs of letters and digits.
pub fn words(text: &str) -> Vec<String> {
    text.split(|c: char| !c.is_alphanumeric()).filter(|w| !w.is_empty()).map(|w| w.to_lowercase()).collect()
}

impl BagOfWords {

    /// The vocabulary of every word in `prompts`, sorted (so the same prompts give the same encoder).
    pub fn from_prompts<S: AsRef<str>>(prompts: &[S]) -> Result<BagOfWords> {
        let vocab: BTreeSet<String> = prompts.iter().flat_map(|p| words(p.as_ref())).collect();
        ensure!(!vocab.is_empty(), "the built-in text encoder needs at least one word in the training prompts");
        Ok(Self::with_vocab(vocab.into_iter().collect()))
    }

    /// Rebuilds the encoder a model saved with [`TextEncoder::state`] (a JSON list of words).
    pub fn from_state(state: &str) -> Result<BagOfWords> {
        let vocab: Vec<String> = serde_json::from_str(state).context("built-in text encoder state is not a JSON list of words")?;
        ensure!(!vocab.is_empty(), "built-in text encoder state has an empty vocabulary");
        Ok(Self::with_vocab(vocab))
    }

    fn with_vocab(vocab: Vec<String>) -> BagOfWords {
        let index = vocab.iter().enumerate().map(|(i, w)| (w.clone(), i)).collect();
        BagOfWords { vocab, index, reported_unknown: HashSet::new() }
    }

    /// The vocabulary, in embedding order.
    pub fn vocab(&self) -> &[String] {
        &self.vocab
    }

    /// The embedding of one prompt (what [`TextEncoder::embed`] returns for it).
    pub fn encode(&mut self, text: &str) -> Vec<f32> {
        let mut v = vec![0.0f32; self.vocab.len()];
        for w in words(text) {
            match self.index.get(&w) {
                Some(&i) => v[i] += 1.0,
                None => {
                    if self.reported_unknown.insert(w.clone()) {
                        eprintln!("text encoder: word {w:?} is not in the training vocabulary; ignored");
                    }
                }
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        if norm > 0.0 {
            v.iter_mut().for_each(|x| *x /= norm);
        }
        v
    }
}

impl TextEncoder for BagOfWords {
    fn id(&self) -> String {
        "builtin".into()
    }

    fn dim(&self) -> usize {
        self.vocab.len()
    }

    fn embed(&mut self, _gpu: &Gpu, texts: &[String]) -> Result<Vec<Vec<f32>>> {
        Ok(texts.iter().map(|t| self.encode(t)).collect())
    }

    fn state(&self) -> String {
        serde_json::to_string(&self.vocab).expect("a list of strings serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_words_normalised_and_skips_unknown() {
        let mut enc = BagOfWords::from_prompts(&["Lift the box.", "Push the table"]).unwrap();
        assert_eq!(enc.vocab(), ["box", "lift", "push", "table", "the"]);
        let e = [enc.encode("the box, THE box!"), enc.encode("zebra")];
        let s = 1.0 / 8f32.sqrt(); // counts box 2, the 2 → norm √8
        assert_eq!(e[0], vec![2.0 * s, 0.0, 0.0, 0.0, 2.0 * s]);
        assert_eq!(e[1], vec![0.0; 5]);
    }

    #[test]
    fn state_round_trip_gives_the_same_embeddings() {
        let mut a = BagOfWords::from_prompts(&["Carry the mop", "rotate the chair"]).unwrap();
        let mut b = BagOfWords::from_state(&a.state()).unwrap();
        assert_eq!(a.encode("carry the chair"), b.encode("carry the chair"));
        assert_ne!(a.encode("carry the chair"), a.encode("carry the mop"));
        assert!(BagOfWords::from_state("{").is_err());
        assert!(super::super::check_same_encoder("builtin", "clip:/x").is_err());
    }
}
