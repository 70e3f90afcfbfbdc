// Shapes of the API's JSON (see /docs for the full OpenAPI schema).

export type Side = "left" | "right";

export interface Candidate {
  id: number;
  x: number;
  y: number;
  side: Side;
}

export interface ImageInfo {
  id: number;
  width: number;
  height: number;
  coverage: number;
  centroid_x: number;
  png_url: string;
  candidates: Candidate[];
}

export interface Task {
  lease_token: string;
  lease_expires_at: string;
  image: ImageInfo;
}

export interface Progress {
  labelled: number;
  skipped: number;
  remaining: number;
  total_images: number;
}

export interface NextResponse {
  task: Task | null;
  progress: Progress;
}

export interface Me {
  id: number;
  name: string;
  role: "demonstrator" | "supervisor" | "client" | "admin";
}
