// Makes golden.json: token ids from Hugging Face tokenizers (the Rust library, npm package
// "tokenizers" 0.23.2) for tokenizer.json on hand-picked texts and every line of corpus.txt.
// Run from this folder: npm install tokenizers@0.23.2 && node make_golden.js
const { Tokenizer } = require('tokenizers');
const fs = require('fs');
const texts = [
  "I'm don't HE'LL it'S", "abc 12345 x2y 3.14159", "h\u00e9llo w\u00f6rld", "\u4f60\u597d\uff0c\u4e16\u754c\u3002",
  "hi \u{1F44B}\u{1F3FD}!! \u{1F468}\u200D\u{1F469}\u200D\u{1F467}", "a\n\n  b   \n", "\t\tx", "a\r\nb\r\n\r\n",
  "cafe\u0301 A\u030a \u212b", "<|im_start|>user\nhi<|im_end|>\n<|im_start|>assistant\n",
  "x \u00a0y\u3000z", "tab\u000bvt\u000cff", "nel\u0085x", "long s: it'\u017f K'\u212a", "   leading and trailing   ",
  "", "\n", " ", "<|endoftext|><|endoftext|>x<|im_end|>", "\u0663\u0664 \u0968\u0969 \u2460\u2461",
  "Stra\u00dfe \u00fcber \u00c4rger", "\u65e5\u672c\u8a9e\u306e\u30c6\u30ad\u30b9\u30c8\u3068\u30ab\u30bf\u30ab\u30ca",
  "\ud55c\uad6d\uc5b4 \ud14d\uc2a4\ud2b8", "\u0645\u0631\u062d\u0628\u0627 \u0628\u0627\u0644\u0639\u0627\u0644\u0645",
  "\u0928\u092e\u0938\u094d\u0924\u0947 \u0926\u0941\u0928\u093f\u092f\u093e", "\u0e2a\u0e27\u0e31\u0e2a\u0e14\u0e35",
  "for (int i = 0; i < n; ++i) { x[i] += 2; }  // comment", "<|vision_pad|><|vision_pad|> the lane",
  "The vehicle turns left at the intersection; the roadside unit's guidance z_inf arrives 100 ms late.",
];
for (const line of fs.readFileSync('corpus.txt', 'utf8').split('\n')) texts.push(line);
texts.push(fs.readFileSync('corpus.txt', 'utf8'));
(async () => {
  const tok = Tokenizer.fromFile('tokenizer.json');
  const out = [];
  for (const text of texts) {
    const enc = await tok.encode(text, null, { addSpecialTokens: false });
    out.push({ text, ids: enc.getIds() });
  }
  fs.writeFileSync('golden.json', JSON.stringify({ generator: 'huggingface tokenizers 0.23.2 (npm)', cases: out }) + '\n');
  console.log(`${out.length} cases`);
})();
