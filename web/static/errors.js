// Page errors are kept for support and for the browser tests: window.__errors. Loaded first, as a
// file: the Content-Security-Policy allows no inline script. A policy violation is an error too.
window.__errors = [];
window.addEventListener("error", (e) => window.__errors.push(String(e.message)));
window.addEventListener("unhandledrejection", (e) => window.__errors.push(String(e.reason)));
document.addEventListener("securitypolicyviolation", (e) =>
  window.__errors.push(`content security policy: ${e.violatedDirective} blocked ${e.blockedURI || "inline code"}`));
(() => { const err = console.error; console.error = (...a) => { window.__errors.push(a.map(String).join(" ")); err(...a); }; })();
