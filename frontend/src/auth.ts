/**
 * Where the bearer token comes from.
 *
 * - ``/s/<token>/...``: a share link; the path's token is the (read-only) bearer token.
 * - ``/#token=<token>``: what ``swarmdeck serve`` prints; the token moves to localStorage and
 *   leaves the address bar (and so the history and any screenshot of it).
 * - otherwise the token kept in localStorage from an earlier visit, or none (sign-in form).
 */

const KEY = "swarmdeck.token";

export interface Auth {
  token: string;
  /** Opened through a share link. */
  shared: boolean;
  /** The path prefix of every page: "" or "/s/<token>". */
  base: string;
}

export function initAuth(): Auth | null {
  const share = /^\/s\/([^/]+)/.exec(location.pathname);
  if (share?.[1]) {
    return { token: decodeURIComponent(share[1]), shared: true, base: `/s/${share[1]}` };
  }
  const fragment = new URLSearchParams(location.hash.replace(/^#/, ""));
  const fromUrl = fragment.get("token");
  if (fromUrl) {
    saveToken(fromUrl);
    fragment.delete("token");
    const rest = fragment.toString();
    history.replaceState(history.state, "", location.pathname + location.search + (rest ? `#${rest}` : ""));
  }
  const token = fromUrl ?? readToken();
  return token ? { token, shared: false, base: "" } : null;
}

export function readToken(): string | null {
  try {
    return localStorage.getItem(KEY);
  } catch {
    return null;
  }
}

export function saveToken(token: string): void {
  try {
    localStorage.setItem(KEY, token);
  } catch {
    // private mode: the token lives for this page only
  }
}

export function forgetToken(): void {
  try {
    localStorage.removeItem(KEY);
  } catch {
    // nothing kept
  }
}
