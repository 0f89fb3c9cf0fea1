-- The SQLite schema GroundGazer made at commit 913a73e (SQLModel create_all, before migrations):
-- the sqlite_master SQL of a fresh data dir of that commit, in creation order.  Made by running
-- that commit's server.db.init_db on an empty file and printing
--   SELECT sql FROM sqlite_master WHERE sql IS NOT NULL AND name NOT LIKE 'sqlite_%' ORDER BY rowid
-- tests/server/test_migrations.py builds a legacy data dir from it.
CREATE TABLE run (
	frames INTEGER NOT NULL, 
	poses INTEGER NOT NULL, 
	dropped INTEGER NOT NULL, 
	unreadable INTEGER NOT NULL, 
	kept_frames INTEGER NOT NULL, 
	name VARCHAR(200) NOT NULL, 
	source VARCHAR(2000) NOT NULL, 
	id INTEGER NOT NULL PRIMARY KEY AUTOINCREMENT, 
	description VARCHAR NOT NULL, 
	rig_path VARCHAR, 
	floor_path VARCHAR, 
	status VARCHAR NOT NULL, 
	started_at DATETIME NOT NULL, 
	stopped_at DATETIME, 
	source_fps FLOAT, 
	anchored_at_frame INTEGER, 
	error VARCHAR
);
CREATE INDEX ix_run_status ON run (status);
CREATE TABLE pose (
	t FLOAT NOT NULL, 
	x_m FLOAT, 
	y_m FLOAT, 
	theta_deg FLOAT, 
	status VARCHAR NOT NULL, 
	anchored BOOLEAN NOT NULL, 
	square_i INTEGER, 
	square_j INTEGER, 
	run_id INTEGER NOT NULL, 
	frame INTEGER NOT NULL, 
	PRIMARY KEY (run_id, frame), 
	FOREIGN KEY(run_id) REFERENCES run (id)
);
CREATE INDEX ix_pose_run_t ON pose (run_id, t, frame);
CREATE TABLE frame_record (
	t FLOAT NOT NULL, 
	width INTEGER NOT NULL, 
	height INTEGER NOT NULL, 
	reason VARCHAR NOT NULL, 
	run_id INTEGER NOT NULL, 
	frame INTEGER NOT NULL, 
	path VARCHAR NOT NULL, 
	PRIMARY KEY (run_id, frame), 
	FOREIGN KEY(run_id) REFERENCES run (id)
);
CREATE TABLE run_event (
	kind VARCHAR NOT NULL, 
	message VARCHAR NOT NULL, 
	frame INTEGER, 
	id INTEGER NOT NULL, 
	run_id INTEGER NOT NULL, 
	at DATETIME NOT NULL, 
	PRIMARY KEY (id), 
	FOREIGN KEY(run_id) REFERENCES run (id)
);
CREATE INDEX ix_run_event_run_id ON run_event (run_id);
CREATE TABLE label (
	id INTEGER NOT NULL, 
	run_id INTEGER NOT NULL, 
	frame INTEGER NOT NULL, 
	t FLOAT NOT NULL, 
	annotator VARCHAR(100) NOT NULL, 
	version INTEGER NOT NULL, 
	status VARCHAR NOT NULL, 
	created_at DATETIME NOT NULL, 
	ended_at DATETIME, 
	supersedes_id INTEGER, 
	superseded_by_id INTEGER, 
	"view" VARCHAR NOT NULL, 
	zoom FLOAT, 
	crosshair_u FLOAT NOT NULL, 
	crosshair_v FLOAT NOT NULL, 
	p1_u FLOAT NOT NULL, 
	p1_v FLOAT NOT NULL, 
	p2_u FLOAT NOT NULL, 
	p2_v FLOAT NOT NULL, 
	p3_u FLOAT NOT NULL, 
	p3_v FLOAT NOT NULL, 
	x_m FLOAT NOT NULL, 
	y_m FLOAT NOT NULL, 
	theta_deg FLOAT NOT NULL, 
	square_i INTEGER NOT NULL, 
	square_j INTEGER NOT NULL, 
	corners_world_json VARCHAR NOT NULL, 
	identity VARCHAR NOT NULL, 
	residual_mm FLOAT NOT NULL, 
	PRIMARY KEY (id), 
	FOREIGN KEY(run_id, frame) REFERENCES frame_record (run_id, frame), 
	FOREIGN KEY(run_id) REFERENCES run (id)
);
CREATE INDEX ix_label_run_frame ON label (run_id, frame);
CREATE UNIQUE INDEX ux_label_active_annotator ON label (run_id, frame, annotator) WHERE status = 'active';
