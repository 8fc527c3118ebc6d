/** What every page gets: who is asking, links under the right base, navigation, the header's
 * connection indicator. */

import type { WhoAmI } from "./api/client.ts";
import type { Auth } from "./auth.ts";
import type { ConfigSchema } from "./form/validate.ts";
import type { ConnectionState } from "./live.ts";

export interface Context {
  auth: Auth;
  who: WhoAmI;
  /** ``path`` under the page base ("/runs/3" -> "/s/<token>/runs/3" on a share page). */
  href(path: string): string;
  navigate(path: string, replace?: boolean): void;
  /** Update the URL's query without a new page (filters, chosen axes). */
  setQuery(params: URLSearchParams): void;
  connection(state: ConnectionState | null, detail?: string): void;
  schema(): Promise<ConfigSchema>;
}

export interface Page {
  title: string;
  el: HTMLElement;
  dispose?(): void;
}

export type PageFactory = (ctx: Context, params: Record<string, string>, query: URLSearchParams) => Page;
