MODULE BothrowThrow
    !***********************************************************************************
    ! bothrow throw server for ABB IRC5 controllers (RobotWare 6, option 616-1 PC Interface
    ! / Socket Messaging), protocol version 1. See docs/real-cell/protocol.md.
    !
    ! One client at a time, one throw at a time:
    !   HELLO <version>            -> HELLO <version> <name>   | ERR <reason>
    !   PING <token>               -> PONG <token>
    !   THROW <seq> <s> <t> <y> <z> -> ACK <seq> | NAK <seq> <reason>, then DONE <seq> | FAIL <seq> <reason>
    !   BYE                        -> connection closed
    ! Units on the wire are SI (m, s); RAPID positions are mm.
    !
    ! Every value is checked here against this module's own bounds, whatever the client
    ! checked. On any error, time-out or lost client the robot goes to pSafe with the
    ! gripper open.
    !***********************************************************************************

    CONST num PROTOCOL_VERSION := 1;
    CONST string ROBOT_NAME := "bothrow-rapid-IRB340";
    ! The controller's address on the cell network and the throw server's port.
    CONST string SERVER_IP := "192.168.125.1";
    CONST num SERVER_PORT := 5500;
    ! Seconds of client silence before it is dropped (the client pings every few seconds).
    CONST num IDLE_TIMEOUT := 30;
    ! Seconds a whole throw (pick, throw, return) may take before it is aborted.
    CONST num THROW_TIMEOUT := 5;
    ! Seconds the gripper needs to close on the object.
    CONST num GRIP_TIME := 0.08;

    ! Bounds, SI units. Keep them equal to (or narrower than) the client's paper preset.
    CONST num S_MIN := -0.2;
    CONST num S_MAX := 0.2;
    CONST num T_MIN := 0.060;
    CONST num T_MAX := 0.110;
    CONST num Y_MIN := 0.04;
    CONST num Y_MAX := 0.10;
    CONST num Z_MIN := 0.04;
    CONST num Z_MAX := 0.09;
    CONST num MAX_SEQ := 8388607;

    ! Throwing move limits: 4 m/s TCP speed, 40 m/s^2 path acceleration (sims.motion.ThrowMove).
    CONST speeddata vThrow := [4000, 500, 5000, 1000];
    CONST speeddata vTravel := [2000, 500, 5000, 1000];
    CONST num ACC_MAX := 40;

    ! Tool, belt work object (x along the belt, y across it towards the bucket, z up) and
    ! poses: set these on the cell during commissioning.
    PERS tooldata tGripper := [TRUE, [[0, 0, 120], [1, 0, 0, 0]], [0.8, [0, 0, 40], [1, 0, 0, 0], 0, 0, 0]];
    PERS wobjdata wobjBelt := [FALSE, TRUE, "", [[0, 0, -900], [1, 0, 0, 0]], [[0, 0, 0], [1, 0, 0, 0]]];
    ! The pick pose on the belt centre line at the pick height (s = 0); s shifts it along y.
    CONST robtarget pPickBase := [[0, 0, 50], [0, 1, 0, 0], [0, 0, 0, 0], [9E9, 9E9, 9E9, 9E9, 9E9, 9E9]];
    ! The safe pose: above the belt, clear of the bucket and of people at the guard.
    CONST robtarget pSafe := [[0, 0, 250], [0, 1, 0, 0], [0, 0, 0, 0], [9E9, 9E9, 9E9, 9E9, 9E9, 9E9]];

    ! Digital output driving the gripper's 5/2 solenoid valve: 1 closes, 0 opens (spring
    ! return: a lost signal opens the gripper, never throws by surprise while moving).
    ! Declared in the I/O configuration as doGripper.

    VAR socketdev server;
    VAR socketdev client;
    VAR string buffer := "";
    VAR string line := "";
    VAR errnum ERR_THROW_TIMEOUT := -1;
    VAR intnum intThrowTimeout;

    PROC main()
        BookErrNo ERR_THROW_TIMEOUT;
        SetDO doGripper, 0;
        SafePose;
        SocketCreate server;
        SocketBind server, SERVER_IP, SERVER_PORT;
        SocketListen server;
        WHILE TRUE DO
            SocketAccept server, client \Time:=WAIT_MAX;
            buffer := "";
            Serve;
            SocketClose client;
            SafePose;
        ENDWHILE
    ERROR
        IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT THEN
            SocketClose client;
            SafePose;
            RETRY;
        ENDIF
        SetDO doGripper, 0;
        SafePose;
        SocketClose server;
        RAISE;
    ENDPROC

    ! Serve one client until it says BYE, falls silent or the link breaks.
    PROC Serve()
        VAR string kind;
        VAR num seq;
        VAR num vals{4};
        VAR bool ok;
        VAR string reason;
        WHILE TRUE DO
            ReadLine;
            kind := Field(line, 1);
            IF kind = "BYE" AND FieldCount(line) = 1 THEN
                RETURN;
            ELSEIF kind = "PING" AND FieldCount(line) = 2 THEN
                IF IntField(line, 2, 0, seq) THEN
                    Send "PONG " + NumToStr(seq, 0);
                ELSE
                    Send "ERR bad-request";
                ENDIF
            ELSEIF kind = "HELLO" AND FieldCount(line) = 2 THEN
                IF IntField(line, 2, 0, seq) AND seq = PROTOCOL_VERSION THEN
                    Send "HELLO " + NumToStr(PROTOCOL_VERSION, 0) + " " + ROBOT_NAME;
                ELSE
                    Send "ERR unsupported-version";
                    RETURN;
                ENDIF
            ELSEIF kind = "THROW" THEN
                IF FieldCount(line) <> 6 OR NOT IntField(line, 2, 1, seq) THEN
                    Send "ERR bad-request";
                ELSE
                    reason := CheckThrow(line, vals);
                    IF reason <> "" THEN
                        Send "NAK " + NumToStr(seq, 0) + " " + reason;
                    ELSE
                        Send "ACK " + NumToStr(seq, 0);
                        ok := DoThrow(vals{1}, vals{2}, vals{3}, vals{4});
                        IF ok THEN
                            Send "DONE " + NumToStr(seq, 0);
                        ELSE
                            Send "FAIL " + NumToStr(seq, 0) + " safe-pose";
                        ENDIF
                    ENDIF
                ENDIF
            ELSE
                Send "ERR bad-request";
            ENDIF
        ENDWHILE
    ENDPROC

    ! Parse the four values of a THROW line into vals and check each against the bounds;
    ! returns "" when all are valid, else the NAK reason.
    FUNC string CheckThrow(string ln, INOUT num vals{*})
        VAR string names{4} := ["s", "t", "y", "z"];
        VAR num lo{4} := [S_MIN, T_MIN, Y_MIN, Z_MIN];
        VAR num hi{4} := [S_MAX, T_MAX, Y_MAX, Z_MAX];
        FOR i FROM 1 TO 4 DO
            IF NOT StrToVal(Field(ln, i + 2), vals{i}) THEN
                RETURN "bad-number " + names{i};
            ENDIF
            IF vals{i} < lo{i} OR vals{i} > hi{i} THEN
                RETURN "bounds " + names{i};
            ENDIF
        ENDFOR
        RETURN "";
    ENDFUNC

    ! Pick the object at lateral position s (m), throw it: displacement (y, z) m along the
    ! cycloid-like limited move, gripper open command t s after the trigger; back to pSafe.
    ! The trigger is the instant the throwing MoveL is issued.
    FUNC bool DoThrow(num s, num t, num y, num z)
        VAR robtarget pPick;
        VAR robtarget pEnd;
        CONNECT intThrowTimeout WITH TrapThrowTimeout;
        ITimer \Single, THROW_TIMEOUT, intThrowTimeout;
        pPick := Offs(pPickBase, 0, 1000 * s, 0);
        SetDO doGripper, 0;
        MoveJ Offs(pPick, 0, 0, 60), vTravel, z10, tGripper \WObj:=wobjBelt;
        MoveL pPick, vTravel, fine, tGripper \WObj:=wobjBelt;
        SetDO doGripper, 1;
        WaitTime GRIP_TIME;
        ! The throw: the open command fires t seconds after the trigger, while the move runs.
        PathAccLim TRUE \AccMax:=ACC_MAX, TRUE \DecelMax:=ACC_MAX;
        pEnd := Offs(pPick, 0, 1000 * y, 1000 * z);
        SetDO \SDelay:=t, doGripper, 0;
        MoveL pEnd, vThrow, fine, tGripper \WObj:=wobjBelt;
        PathAccLim FALSE, FALSE;
        WaitTime 0.1;
        SetDO doGripper, 0;
        MoveJ pSafe, vTravel, fine, tGripper \WObj:=wobjBelt;
        IDelete intThrowTimeout;
        RETURN TRUE;
    ERROR
        IDelete intThrowTimeout;
        ErrWrite \W, "bothrow", "throw aborted, ERRNO " + NumToStr(ERRNO, 0);
        StopMove;
        ClearPath;
        StartMove;
        PathAccLim FALSE, FALSE;
        SetDO doGripper, 0;
        SafePose;
        RETURN FALSE;
    ENDFUNC

    TRAP TrapThrowTimeout
        RAISE ERR_THROW_TIMEOUT;
    ENDTRAP

    PROC SafePose()
        PathAccLim FALSE, FALSE;
        MoveJ pSafe, vTravel, fine, tGripper \WObj:=wobjBelt;
    ENDPROC

    ! Read one line (without its newline) into `line`; a line over 80 characters is refused.
    PROC ReadLine()
        VAR string chunk;
        VAR num nl;
        WHILE TRUE DO
            nl := StrFind(buffer, 1, "\0A");
            IF nl <= StrLen(buffer) THEN
                line := StrPart(buffer, 1, nl - 1);
                IF nl < StrLen(buffer) THEN
                    buffer := StrPart(buffer, nl + 1, StrLen(buffer) - nl);
                ELSE
                    buffer := "";
                ENDIF
                ! Accept CRLF.
                IF StrLen(line) > 0 AND StrPart(line, StrLen(line), 1) = "\0D" THEN
                    line := StrPart(line, 1, StrLen(line) - 1);
                ENDIF
                RETURN;
            ENDIF
            IF StrLen(buffer) >= 80 THEN
                buffer := "";
                Send "ERR line-too-long";
            ENDIF
            SocketReceive client \Str:=chunk \ReadNoOfBytes:=80 - StrLen(buffer) \Time:=IDLE_TIMEOUT;
            buffer := buffer + chunk;
        ENDWHILE
    ENDPROC

    PROC Send(string text)
        SocketSend client \Str:=text + "\0A";
    ENDPROC

    ! Number of space-separated fields in ln (single spaces; an empty field makes it invalid).
    FUNC num FieldCount(string ln)
        VAR num n := 1;
        IF StrLen(ln) = 0 THEN
            RETURN 0;
        ENDIF
        FOR i FROM 1 TO StrLen(ln) DO
            IF StrPart(ln, i, 1) = " " THEN
                n := n + 1;
            ENDIF
        ENDFOR
        RETURN n;
    ENDFUNC

    ! Field k (1-based) of ln, "" when absent.
    FUNC string Field(string ln, num k)
        VAR num start := 1;
        VAR num stop;
        FOR i FROM 2 TO k DO
            start := StrFind(ln, start, " ") + 1;
            IF start > StrLen(ln) THEN
                RETURN "";
            ENDIF
        ENDFOR
        stop := StrFind(ln, start, " ");
        RETURN StrPart(ln, start, stop - start);
    ENDFUNC

    ! Field k as an integer in [lo, MAX_SEQ]: digits only.
    FUNC bool IntField(string ln, num k, num lo, INOUT num value)
        VAR string f;
        f := Field(ln, k);
        IF StrLen(f) = 0 OR StrLen(f) > 7 OR StrMemb(f, 1, STR_DIGIT) = FALSE THEN
            RETURN FALSE;
        ENDIF
        IF StrFind(f, 1, STR_DIGIT \NotInSet) <= StrLen(f) THEN
            RETURN FALSE;
        ENDIF
        IF NOT StrToVal(f, value) THEN
            RETURN FALSE;
        ENDIF
        RETURN value >= lo AND value <= MAX_SEQ;
    ENDFUNC
ENDMODULE
