import { defineConfig } from "vite";

// The backend serves dist/: "/" and every non-/api path get index.html, "/assets/*" is static.
// `npm run dev` proxies the API to a backend on :8000 (started with `make serve`).
export default defineConfig({
  base: "/",
  build: { outDir: "dist", emptyOutDir: true, sourcemap: true, chunkSizeWarningLimit: 300 },
  server: {
    proxy: { "/api": { target: "http://127.0.0.1:8000", ws: true, changeOrigin: false } },
  },
});
