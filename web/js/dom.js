// Small DOM helpers shared by the pages (no HTML strings are ever interpreted).

/** `document.querySelector`. */
export const $ = (sel, el = document) => el.querySelector(sel);

/** An element with attributes (`text`, `class`, `on<event>` handled) and children. */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === null || v === undefined || v === false) continue;
    if (k === "class") el.className = v;
    else if (k === "text") el.textContent = v;
    else if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else el.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) el.append(c);
  return el;
}

/** Inline text with `code` spans and **bold** as DOM nodes. */
export function inline(text) {
  const out = [];
  const re = /`([^`]+)`|\*\*([^*]+)\*\*/g;
  let last = 0;
  let m;
  while ((m = re.exec(text))) {
    if (m.index > last) out.push(document.createTextNode(text.slice(last, m.index)));
    out.push(m[1] !== undefined ? h("code", { text: m[1] }) : h("strong", { text: m[2] }));
    last = re.lastIndex;
  }
  if (last < text.length) out.push(document.createTextNode(text.slice(last)));
  return out;
}

/** Paragraphs and `- ` lists of a description. */
export function prose(text) {
  const box = h("div", { class: "prose" });
  for (const block of String(text || "").split(/\n\s*\n/)) {
    const lines = block.split("\n");
    if (lines.every((l) => /^\s*[-*] /.test(l) || /^\s{2,}\S/.test(l))) {
      const ul = h("ul");
      for (const l of lines) {
        if (/^\s*[-*] /.test(l)) ul.append(h("li", {}, inline(l.replace(/^\s*[-*] /, ""))));
        else if (ul.lastChild) ul.lastChild.append(" ", ...inline(l.trim()));
      }
      box.append(ul);
    } else if (block.trim()) {
      box.append(h("p", {}, inline(block.replace(/\n/g, " "))));
    }
  }
  return box;
}

/** One line of inline text (newlines as spaces). */
export function short(text) {
  return h("span", {}, inline(String(text || "").replace(/\n/g, " ")));
}
