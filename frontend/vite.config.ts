// Vite config of the operator console. No React plugin: esbuild's automatic JSX runtime is enough (no fast
// refresh in development, which the console does not need). The dev server proxies the job service (same origin
// in development as in production, where `cspr api` serves the built console at `/`).
import { defineConfig } from "vitest/config";

const api = process.env.CSPR_CONSOLE_API ?? "http://127.0.0.1:8000";

export default defineConfig({
  esbuild: { jsx: "automatic" },
  build: { outDir: "dist", sourcemap: false, chunkSizeWarningLimit: 400 },
  server: {
    host: "127.0.0.1",
    port: 5173,
    proxy: {
      "/api": { target: api, ws: true, changeOrigin: false },
      "/health": { target: api },
      "/openapi.json": { target: api },
    },
  },
  test: { include: ["src/**/*.test.ts"], environment: "node" },
});
